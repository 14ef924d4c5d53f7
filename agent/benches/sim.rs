//! Simulator speed: one laser scan, one RGB-D frame, ten simulated minutes of the arena.
//! `cargo bench -p agent --bench sim`

use agent::rng::Rng;
use agent::sense::sim::raster::{DepthBuffer, Face, rasterize, static_faces};
use agent::sense::sim::rgbd::RgbdCamera;
use agent::sense::sim::world::load_world;
use agent::sense::sim::{SimConfig, Simulator};
use criterion::{Criterion, criterion_group, criterion_main};
use glam::DVec3;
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
        b.iter(|| {
            black_box(sim.laser().scan(
                0.0,
                &pose,
                agent::control::Twist::default(),
                sim.scene(),
                &mut rng,
            ))
        })
    });
    // Baseline: the same 1081 rays tested against every solid, without the grid.
    let origin = sim.laser().sensor_pose(&pose);
    let dirs: Vec<DVec3> = (0..1081)
        .map(|i| {
            let a = (-135.0 + 0.25 * f64::from(i)).to_radians();
            origin.transform_vector(DVec3::new(a.cos(), a.sin(), 0.0))
        })
        .collect();
    c.bench_function("laser scan baseline: every solid per ray", |b| {
        b.iter(|| {
            for d in &dirs {
                black_box(
                    sim.scene()
                        .cast_ray_exhaustive(origin.translation, *d, 30.0),
                );
            }
        })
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
    // Baseline: depth by casting one ray per pixel through the grid.
    let rays: Vec<DVec3> = (0..480)
        .flat_map(|v| {
            (0..640).map(move |u| {
                DVec3::new(
                    (f64::from(u) - intrinsics.cx) / intrinsics.fx,
                    (f64::from(v) - intrinsics.cy) / intrinsics.fy,
                    1.0,
                )
                .normalize()
            })
        })
        .collect();
    c.bench_function("rgb-d depth baseline: one ray cast per pixel", |b| {
        b.iter(|| {
            for r in &rays {
                let d = pose.transform_vector(*r);
                black_box(sim.scene().cast_ray(pose.translation, d, 30.0));
            }
        })
    });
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
