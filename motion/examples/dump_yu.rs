fn main() {
    let d = motion::paper2::paper_dmp();
    println!("g={} tau={} w={:?}", d.goal()[0], d.tau(), d.weights(0));
    let r = d.rollout(2100, 0.004);
    for k in (0..2100).step_by(100) {
        println!(
            "{} {:.9} {:.6}",
            (k + 1) as f64 * 0.004,
            r[k].y[0],
            r[k].ydd[0]
        );
    }
}
