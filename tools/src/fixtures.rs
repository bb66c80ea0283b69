//! The DMP files shipped in `config/dmp/`, and how they are made: tests
//! check that the shipped files are exactly what this code produces
//! (`SNAPCELL_WRITE_FIXTURES=1 cargo test -p snapcell fixtures` rewrites them).
//! And the shipped scenarios that tests of the tools start from.

use motion::dmp::{Dmp, DmpParams};
use motion::file::DmpFile;

/// Time the shipped files name as their creation.
pub const CREATED_AT: &str = "2026-12-13T00:00:00Z";

/// Paper II's primitive, fitted from its demonstration.
///
/// The shipped files stay at schema version 1 (no history fields), which
/// every build reads: they are the test that version-1 files still load.
pub fn paper2() -> DmpFile {
    v1(DmpFile::from_dmp(
        &motion::paper2::paper_dmp(),
        "paper2",
        "Paper II demonstration: y(t) = max(0, -sin(2 pi t / 2.5)), 1000 samples + 50 held, 250 Hz",
        CREATED_AT,
        None,
    ))
}

fn v1(file: DmpFile) -> DmpFile {
    DmpFile {
        schema_version: 1,
        ..file
    }
}

/// Start and goal of the 7-joint reach.
pub const REACH7_START: [f64; 7] = [0.0, -0.5, 0.0, -1.8, 0.0, 1.3, 0.7];
/// Goal of the 7-joint reach.
pub const REACH7_GOAL: [f64; 7] = [0.4, -0.2, -0.3, -1.4, 0.25, 1.0, 0.9];

/// A 7-joint reach fitted from a 3 s minimum-jerk demonstration (+0.2 s held).
pub fn reach7() -> DmpFile {
    let dt = motion::DT;
    let moving = 750;
    let held = 50;
    let mut demo = Vec::with_capacity((moving + held) * 7);
    for k in 0..moving + held {
        let s = (k.min(moving - 1)) as f64 / (moving - 1) as f64;
        let blend = 10.0 * s.powi(3) - 15.0 * s.powi(4) + 6.0 * s.powi(5);
        for j in 0..7 {
            demo.push(REACH7_START[j] + blend * (REACH7_GOAL[j] - REACH7_START[j]));
        }
    }
    let dmp = Dmp::fit(&demo, 7, dt, DmpParams::default()).expect("the reach demonstration fits");
    v1(DmpFile::from_dmp(
        &dmp,
        "reach7",
        "7-joint reach, minimum-jerk demonstration of 3 s, from the default cell's start pose",
        CREATED_AT,
        None,
    ))
}

/// The press task's scenario as shipped (`config/scenarios/press.toml`).
pub fn press_scenario() -> runtime::config::CellConfig {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../config/scenarios/press.toml"
    );
    runtime::config::CellConfig::load(std::path::Path::new(path))
        .expect("the shipped press scenario loads")
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn shipped(name: &str) -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("../config/dmp/{name}.json"))
    }

    #[test]
    fn shipped_dmp_files_are_what_the_code_makes() {
        for (name, file) in [("paper2", paper2()), ("reach7", reach7())] {
            let path = shipped(name);
            if std::env::var_os("SNAPCELL_WRITE_FIXTURES").is_some() {
                file.save(&path).unwrap();
            }
            let loaded = motion::file::load_file(&path, None).unwrap();
            assert_eq!(loaded, file, "{} is stale: rewrite it", path.display());
        }
    }

    #[test]
    fn the_reach_ends_at_its_goal() {
        let dmp = reach7().to_dmp().unwrap();
        let last = dmp.rollout(2000, motion::DT).last().unwrap().y;
        for j in 0..7 {
            assert!((last[j] - REACH7_GOAL[j]).abs() < 1e-4);
        }
    }
}
