//! Encode + decode time of one EGM exchange: the simulated controller's
//! `EgmRobot` decoded, judged and mapped on the cell's side, and the
//! `EgmSensor` answer encoded (7 joints, with and without a speed
//! reference); and the raw prost round trip of each message.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use egm::codec::CodecPath;
use egm::controller::{Controller, ControllerConfig};
use egm::mapping::{AxisMap, SeventhAxis};
use egm::proto::{EgmRobot, EgmSensor};
use prost::Message;

fn robot_datagrams(n: usize) -> Vec<Vec<u8>> {
    let mut c = Controller::new(ControllerConfig::default()).unwrap();
    let mut out = Vec::new();
    for k in 0..n as u64 {
        c.tick(k * egm::CYCLE_NS, &mut out);
    }
    out.into_iter().map(|o| o.bytes).collect()
}

fn bench(c: &mut Criterion) {
    let grams = robot_datagrams(1000);
    let from = "127.0.0.1:6511".parse().unwrap();
    let axes = AxisMap::new(7, SeventhAxis::Rotational).unwrap();
    let q = [0.1, -0.2, 0.3, -0.4, 0.5, -0.6, 0.7];
    let qd = [0.01; 7];
    let mut path = CodecPath::new(axes, from);
    let mut i = 0usize;
    let mut t = 0u64;
    c.bench_function(
        "egm pair: decode+judge+map EgmRobot, encode EgmSensor",
        |b| {
            b.iter(|| {
                // successive seqnos, so every datagram is applied
                let bytes = &grams[i % grams.len()];
                i += 1;
                t += egm::CYCLE_NS;
                if i.is_multiple_of(grams.len()) {
                    path = CodecPath::new(axes, from);
                }
                let f = path.receive(t, black_box(bytes));
                black_box(f);
                black_box(path.answer(1, &q, Some(&qd)).len())
            })
        },
    );
    let robot = EgmRobot::decode(grams[0].as_slice()).unwrap();
    let mut enc = egm::mapping::SensorEncoder::new(axes, 0);
    let sensor = EgmSensor::decode(enc.encode(0, &q, Some(&qd)).unwrap()).unwrap();
    let mut buf = Vec::with_capacity(512);
    c.bench_function("prost EgmRobot encode+decode", |b| {
        b.iter(|| {
            buf.clear();
            black_box(&robot).encode(&mut buf).unwrap();
            black_box(EgmRobot::decode(buf.as_slice()).unwrap())
        })
    });
    c.bench_function("prost EgmSensor encode+decode", |b| {
        b.iter(|| {
            buf.clear();
            black_box(&sensor).encode(&mut buf).unwrap();
            black_box(EgmSensor::decode(buf.as_slice()).unwrap())
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
