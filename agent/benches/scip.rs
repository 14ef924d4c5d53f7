//! The cost of reading one scan off the wire: a 1081-step MD (or ME) reply (UTM-30LX,
//! UST-10LX) found in the byte stream, checked, decoded and turned into a `LaserScan`. The
//! issue's budget is 50 µs a scan; compare the median criterion prints with it.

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
    for (name, echo, encoding) in [
        ("MD 1081 steps", "MD0000108001000", Encoding::Three),
        (
            "ME 1081 steps",
            "ME0000108001000",
            Encoding::ThreeWithIntensity,
        ),
    ] {
        let mut frame = Vec::new();
        scip::write_reply(
            echo,
            Status::SCAN,
            &scip::scan_lines(123_456, &ranges, &intensities, encoding),
            &mut frame,
        );
        let mut raw = RawScan::default();
        c.bench_function(name, |b| {
            b.iter(|| {
                let frame = black_box(&frame);
                let end = scip::frame_end(frame).unwrap();
                let reply = Reply::parse(&frame[..end]).unwrap();
                scip::decode_scan(&reply.lines, encoding, &mut raw).unwrap();
                black_box(to_laser_scan(&p, &raw, 1.0))
            })
        });
    }
}

criterion_group!(benches, decode);
criterion_main!(benches);
