//! Keyframes made from real RGB-D frames (`../shared/data/rgbd/slambook`): depth survives the
//! wire exactly, colour closely, and the bytes per keyframe are known.

use proto::codec;
use proto::geometry::Pose3;
use proto::keyframe::{Intrinsics, Keyframe, KeyframeHeader};
use proto::messages::AgentMessage;

fn shared_data(relative: &str) -> std::path::PathBuf {
    let path = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/data")
        .join(relative);
    assert!(
        path.exists(),
        "missing real data {}: the tests need ../shared/data beside the repository (see its README)",
        path.display()
    );
    path
}

#[test]
fn real_frames_cross_the_wire_with_exact_depth_in_a_fraction_of_their_raw_size() {
    for n in 1..=5 {
        let depth = image::open(shared_data(&format!("rgbd/slambook/depth_{n}.pgm")))
            .expect("depth PGM reads")
            .into_luma16();
        let colour = image::open(shared_data(&format!("rgbd/slambook/color_{n}.png")))
            .expect("colour PNG reads")
            .into_rgb8();
        let (w, h) = depth.dimensions();
        assert_eq!(colour.dimensions(), (w, h));
        let intrinsics = Intrinsics {
            fx: 518.0,
            fy: 519.0,
            cx: 325.5,
            cy: 253.5,
            width: w,
            height: h,
        };
        let header = KeyframeHeader {
            id: n,
            stamp: 0.0,
            camera_pose: Pose3::default(),
            intrinsics,
            depth_scale: 0.001,
        };
        let k = Keyframe::pack(header, depth.as_raw(), colour.as_raw(), 90).unwrap();
        assert_eq!(
            &k.depth().unwrap(),
            depth.as_raw(),
            "frame {n}: depth lossless"
        );
        let got = k.colour().unwrap();
        let mean_error = got
            .iter()
            .zip(colour.as_raw())
            .map(|(a, b)| (f64::from(*a) - f64::from(*b)).abs())
            .sum::<f64>()
            / got.len() as f64;
        assert!(mean_error < 4.0, "frame {n}: JPEG mean error {mean_error}");
        let frame = codec::encode_frame(&AgentMessage::Keyframe(Box::new(k.clone()))).unwrap();
        let raw = (w * h) as usize * (2 + 3);
        println!(
            "frame {n}: {} bytes on the wire (depth {} + colour {}), raw {raw} ({:.1} %)",
            frame.len(),
            k.depth_png.len(),
            k.colour_jpeg.len(),
            100.0 * frame.len() as f64 / raw as f64
        );
        assert!(frame.len() < raw / 2, "frame {n}: {} bytes", frame.len());
    }
}
