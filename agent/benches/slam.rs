//! Tracking, FastSLAM and loop-closure search speed on the real Intel log.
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

/// Scans of the simulator's Hokuyo UTM-30LX (1081 beams, 40 Hz) driving the arena, and the
/// laser's mount: the robot's own laser, where Intel's has 180 beams.
fn simulated_scans(n: usize) -> (Vec<LaserScan>, Pose2) {
    use agent::sense::SensorEvent;
    use agent::sense::sim::world::load_world;
    use agent::sense::sim::{SimConfig, Simulator};
    let mut config = SimConfig::default();
    config.rgbd.enabled = false;
    config.thermal.enabled = false;
    let world = load_world("arena", &config.robot).expect("the built-in arena loads");
    let mount = agent::platform::sim::describe(&config).laser_mount();
    let mut sim = Simulator::new(world, config, 1);
    let mut scans = Vec::new();
    while scans.len() < n {
        let event = sim.next_event();
        if let SensorEvent::Laser(scan) = event.sensor
            && sim.time() > 2.0
        {
            scans.push(scan);
        }
    }
    (scans, mount)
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
    let (scans, mount) = simulated_scans(SCANS);
    c.bench_function(
        &format!("track {SCANS} simulated UTM-30LX scans (1081 beams), OgMbicp"),
        |b| {
            b.iter(|| {
                let mut tracker = Tracker::new(TrackerConfig::default());
                for scan in &scans {
                    black_box(tracker.track(scan, mount, None, None));
                }
            })
        },
    );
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

/// One loop-closure search of a scan in a submap of the scans before it, from a guess 0.64 m
/// and 6° off: branch and bound against the exhaustive search of the same window.
fn closure_search(c: &mut Criterion) {
    use agent::slam::grid::{LogOdds, OccupancyGrid};
    use agent::track::correlative::{SearchWindow, Strategy, search_with};
    let scans = intel_scans(SCANS + 1);
    let mut tracker = Tracker::new(TrackerConfig::default());
    let mut grid = OccupancyGrid::new(0.05);
    for scan in &scans[..SCANS] {
        let pose = tracker.track(scan, Pose2::default(), None, None).pose;
        agent::slam::fastslam::integrate_scan(&mut grid, scan, pose, 15.0, &LogOdds::default());
    }
    let last = &scans[SCANS];
    let truth = tracker.track(last, Pose2::default(), None, None).pose;
    let field = grid.likelihood_field(0.05).expect("the submap has walls");
    let points =
        agent::track::points::ScanPoints::from_scan(last, 1, 0.0, 15.0, &Default::default()).points;
    let guess = truth.compose(&Pose2::new(0.5, -0.4, 0.1));
    let window = SearchWindow {
        linear: 1.5,
        angular: 15f64.to_radians(),
    };
    let mut group = c.benchmark_group("loop closure search, 1.5 m x 15 deg");
    group.sample_size(10);
    for strategy in [Strategy::BranchAndBound, Strategy::Exhaustive] {
        group.bench_function(format!("{strategy:?}"), |b| {
            b.iter(|| black_box(search_with(&field, &points, guess, window, 0.5, strategy)))
        });
    }
    group.finish();
}

criterion_group!(benches, tracking, filter_update, closure_search);
criterion_main!(benches);
