//! The cost of reading one scan off the wire: a 1081-step MD reply (UTM-30LX, UST-10LX)
//! framed, checked, decoded and turned into a `LaserScan`, against the 50 µs budget.

use agent::sense::hokuyo::driver::to_laser_scan;
use agent::sense::hokuyo::model::Model;
use agent::sense::hokuyo::scip::{self, Encoding, RawScan, Reply, Status};
use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;

fn decode(c: &mut Criterion) {
    let p = Model::Utm30lx.parameters();
    let ranges: Vec<u32> = (0..p.steps() as u32)
        .map(|k| 500 + (k * 37) % 29_000)
        .collect();
    let intensities: Vec<u32> = ranges.iter().map(|r| 8000 - r / 4).collect();
    for (name, encoding) in [
        ("MD 1081 steps", Encoding::Three),
        ("ME 1081 steps", Encoding::ThreeWithIntensity),
    ] {
        let mut frame = Vec::new();
        scip::write_reply(
            "MD0000108001000",
            Status::SCAN,
            &scip::scan_lines(123_456, &ranges, &intensities, encoding),
            &mut frame,
        );
        let mut raw = RawScan::default();
        c.bench_function(name, |b| {
            b.iter(|| {
                let reply = Reply::parse(black_box(&frame)).unwrap();
                scip::decode_scan(&reply.lines, encoding, &mut raw).unwrap();
                black_box(to_laser_scan(&p, &raw, 1.0))
            })
        });
    }
}

criterion_group!(benches, decode);
criterion_main!(benches);
