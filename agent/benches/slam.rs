//! Tracking and FastSLAM speed on the real Intel log.
//! `cargo bench -p agent --bench slam`

use agent::geom::Pose2;
use agent::sense::LaserScan;
use agent::sense::carmen::{CarmenReader, CarmenRecord};
use agent::slam::fastslam::{FastSlam, FastSlamConfig};
use agent::track::{Tracker, TrackerConfig, TrackerKind};
use criterion::{BatchSize, Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use std::io::BufReader;
use std::path::PathBuf;

const SCANS: usize = 200;

fn intel_scans(n: usize) -> Vec<LaserScan> {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/intel/intel.clf");
    let file = std::fs::File::open(&path).unwrap_or_else(|e| {
        panic!(
            "the benchmark needs {} (../shared/data): {e}",
            path.display()
        )
    });
    CarmenReader::new(BufReader::new(file), "intel.clf")
        .filter_map(|r| match r.expect("the Intel log reads") {
            CarmenRecord::Laser(l) => Some(l.scan),
            _ => None,
        })
        .skip(500)
        .take(n)
        .collect()
}

fn tracking(c: &mut Criterion) {
    let scans = intel_scans(SCANS);
    for kind in [TrackerKind::OgMbicp, TrackerKind::Mbicp] {
        c.bench_function(&format!("track {SCANS} Intel scans, {kind:?}"), |b| {
            b.iter(|| {
                let mut tracker = Tracker::new(TrackerConfig {
                    kind,
                    ..TrackerConfig::default()
                });
                for scan in &scans {
                    black_box(tracker.track(scan, Pose2::default(), None, None));
                }
            })
        });
    }
}

fn filter_update(c: &mut Criterion) {
    let scans = intel_scans(SCANS + 1);
    for particles in [30, 100] {
        let mut tracker = Tracker::new(TrackerConfig::default());
        let mut filter = FastSlam::new(FastSlamConfig {
            particles,
            ..FastSlamConfig::default()
        });
        for (i, scan) in scans[..SCANS].iter().enumerate() {
            let update = tracker.track(scan, Pose2::default(), None, None);
            filter.process(i, scan, Pose2::default(), update.increment);
        }
        let last = &scans[SCANS];
        // An increment past the update threshold, so that every call is a full update.
        let step = Pose2::new(0.25, 0.0, 0.0);
        c.bench_function(&format!("fastslam update, {particles} particles"), |b| {
            b.iter_batched(
                || filter.clone(),
                |mut f| {
                    f.process(SCANS, last, Pose2::default(), step);
                    black_box(f.updates())
                },
                BatchSize::SmallInput,
            )
        });
    }
}

criterion_group!(benches, tracking, filter_update);
criterion_main!(benches);
