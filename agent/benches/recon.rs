//! Speed of the reconstruction on real 640 × 480 Kinect frames (`../shared/data/rgbd`): plane
//! segmentation of one frame (back-projection, clustering, growing, hulls), one thread; and
//! point-to-plane ICP of one keyframe pair (slambook frames 1 and 2, from their poses).
//! `cargo bench -p agent --bench recon`

use agent::recon::cloud::OrganisedCloud;
use agent::recon::frames::{Layout, LoadOptions, load};
use agent::recon::fuse::plane_normals;
use agent::recon::icp::{IcpConfig, KeyframeSurface, Surfaces, align};
use agent::recon::segment::{SegmentConfig, segment};
use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use std::path::PathBuf;

fn frames(folder: &str, layout: Layout, intrinsics: [f64; 4]) -> agent::recon::frames::FrameSet {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/data/rgbd")
        .join(folder);
    load(
        &dir,
        &LoadOptions {
            intrinsics: Some(intrinsics),
            ..LoadOptions::new(layout)
        },
    )
    .unwrap_or_else(|e| {
        panic!(
            "the benchmark needs {} (../shared/data): {e:#}",
            dir.display()
        )
    })
}

fn bench(c: &mut Criterion) {
    let config = SegmentConfig::default();
    let tum = frames("tum", Layout::Tum, [517.3, 516.5, 318.6, 255.3]);
    let slambook = frames("slambook", Layout::Slambook, [518.0, 519.0, 325.5, 253.5]);
    for (name, frame) in [("tum", &tum.frames[0]), ("slambook 1", &slambook.frames[0])] {
        c.bench_function(&format!("segment 640x480 {name}"), |b| {
            b.iter(|| {
                let cloud = OrganisedCloud::from_depth(black_box(&frame.depth), &frame.intrinsics);
                black_box(segment(&cloud, &frame.rgb, &frame.intrinsics, &config))
            })
        });
    }
    let (a, b) = (&slambook.frames[0], &slambook.frames[1]);
    let cloud_a = OrganisedCloud::from_depth(&a.depth, &a.intrinsics);
    let cloud_b = OrganisedCloud::from_depth(&b.depth, &b.intrinsics);
    let normals_a = plane_normals(&cloud_a, &segment(&cloud_a, &a.rgb, &a.intrinsics, &config));
    let normals_b = plane_normals(&cloud_b, &segment(&cloud_b, &b.rgb, &b.intrinsics, &config));
    let icp = IcpConfig::default();
    c.bench_function("icp keyframe pair slambook 2 to 1", |bench| {
        bench.iter(|| {
            let surfaces = Surfaces {
                keyframes: vec![KeyframeSurface {
                    cloud: &cloud_a,
                    normals: &normals_a,
                    intrinsics: &a.intrinsics,
                    camera: a.camera,
                }],
                floor: None,
                walls: None,
                scan: None,
            };
            black_box(align(&cloud_b, &normals_b, None, b.camera, &surfaces, &icp))
        })
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30);
    targets = bench
}
criterion_main!(benches);
