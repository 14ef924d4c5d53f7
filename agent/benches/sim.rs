//! Simulator speed: one laser scan, one RGB-D frame, ten simulated minutes of the arena.
//! `cargo bench -p agent --bench sim`

use agent::rng::Rng;
use agent::sense::sim::raster::{DepthBuffer, Face, rasterize, static_faces};
use agent::sense::sim::rgbd::RgbdCamera;
use agent::sense::sim::world::load_world;
use agent::sense::sim::{SimConfig, Simulator};
use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use std::time::Duration;

fn arena(config: &SimConfig) -> Simulator {
    let world = load_world("arena", &config.robot).expect("the built-in arena loads");
    Simulator::new(world, config.clone(), 7)
}

fn laser_scan(c: &mut Criterion) {
    let sim = arena(&SimConfig::default());
    let mut rng = Rng::new(1, "bench");
    let pose = sim.robot().pose3();
    c.bench_function("laser scan, UTM-30LX 1081 beams, arena", |b| {
        b.iter(|| black_box(sim.laser().scan(0.0, &pose, sim.scene(), &mut rng)))
    });
}

fn rgbd_frame(c: &mut Criterion) {
    let config = SimConfig::default();
    let sim = arena(&config);
    let faces: Vec<Face> = static_faces(sim.world());
    let mut camera = RgbdCamera::new(config.rgbd.clone());
    let mut rng = Rng::new(1, "bench");
    let pose = sim.camera_pose();
    let arm = agent::sense::ArmState {
        time: 0.0,
        joints: config.arm.pose,
    };
    c.bench_function("rgb-d frame 640x480, arena", |b| {
        b.iter(|| black_box(camera.capture(0.0, &pose, arm, sim.world(), &[&faces], &mut rng)))
    });
    let intrinsics = *camera.intrinsics();
    let mut buffer = DepthBuffer::new(640, 480);
    c.bench_function("rgb-d frame 640x480, arena, rasterising only", |b| {
        b.iter(|| {
            rasterize(&mut buffer, &pose, &intrinsics, 0.05, &[&faces]);
            black_box(buffer.face[0])
        })
    });
}

fn ten_minutes(c: &mut Criterion) {
    let mut config = SimConfig::default();
    config.rgbd.enabled = false;
    config.thermal.enabled = false;
    let mut group = c.benchmark_group("arena");
    group.sample_size(10);
    group.measurement_time(Duration::from_secs(60));
    group.bench_function("10 simulated minutes, laser + odometry + imu", |b| {
        b.iter(|| {
            let mut sim = arena(&config);
            let mut scans = 0u32;
            while sim.time() < 600.0 {
                if let agent::sense::SensorEvent::Laser(_) = sim.next_event().sensor {
                    scans += 1;
                }
            }
            black_box(scans)
        })
    });
    group.finish();
}

criterion_group!(benches, laser_scan, rgbd_frame, ten_minutes);
criterion_main!(benches);
