//! Keyframes to GPU points: each pixel with a depth return de-projected into the camera's
//! optical frame (z forward, x right, y down), with its colour; the keyframe's pose places them.

use super::gpu::PointVertex;
use glam::{Mat4, Quat, Vec3};
use proto::geometry::Pose3;
use proto::keyframe::{Keyframe, KeyframeError};

/// The map-from-camera transform of a pose.
pub fn pose_matrix(pose: &Pose3) -> Mat4 {
    let [x, y, z, w] = pose.rotation.map(|v| v as f32);
    let rotation = Quat::from_xyzw(x, y, z, w).normalize();
    let t = pose.translation.map(|v| v as f32);
    Mat4::from_rotation_translation(rotation, Vec3::from_array(t))
}

/// The pose of a level camera at `translation` looking along map +x: its optical z along x, its
/// x along −y and its y along −z.
pub fn camera_looking_along_x(translation: [f64; 3]) -> Pose3 {
    let q = Quat::from_mat3(&glam::Mat3::from_cols(-Vec3::Y, -Vec3::Z, Vec3::X));
    Pose3 {
        translation,
        rotation: [q.x, q.y, q.z, q.w].map(f64::from),
    }
}

/// Depth returns nearer than this are the camera's own housing or noise (m).
const MIN_RANGE: f32 = 0.1;

/// De-projects every `stride`-th pixel of each `stride`-th row of a keyframe with a depth
/// return, in its camera's frame.
pub fn deproject(keyframe: &Keyframe, stride: u32) -> Result<Vec<PointVertex>, KeyframeError> {
    let depth = keyframe.depth()?;
    let colour = keyframe.colour()?;
    let h = &keyframe.header;
    let k = h.intrinsics;
    let (fx, fy, cx, cy) = (k.fx as f32, k.fy as f32, k.cx as f32, k.cy as f32);
    let stride = stride.max(1) as usize;
    let (width, height) = (k.width as usize, k.height as usize);
    let scale = h.depth_scale as f32;
    let mut points = Vec::with_capacity(width * height / (stride * stride));
    for v in (0..height).step_by(stride) {
        for u in (0..width).step_by(stride) {
            let i = v * width + u;
            let d = f32::from(depth[i]) * scale;
            if d < MIN_RANGE || !d.is_finite() {
                continue;
            }
            let c = &colour[3 * i..3 * i + 3];
            points.push(PointVertex {
                position: [(u as f32 - cx) * d / fx, (v as f32 - cy) * d / fy, d],
                colour: [c[0], c[1], c[2], 255],
            });
        }
    }
    Ok(points)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proto::keyframe::{Intrinsics, KeyframeHeader};

    #[test]
    fn a_wall_two_metres_ahead_of_a_camera_looking_along_x_lands_at_x_2() {
        let (width, height) = (8u32, 6u32);
        let intrinsics = Intrinsics {
            fx: 4.0,
            fy: 4.0,
            cx: 3.5,
            cy: 2.5,
            width,
            height,
        };
        let mut depth = vec![2000u16; (width * height) as usize];
        depth[0] = 0;
        let colour = vec![200u8; (3 * width * height) as usize];
        let header = KeyframeHeader {
            id: 1,
            stamp: 0.0,
            camera_pose: camera_looking_along_x([1.0, 0.0, 0.5]),
            intrinsics,
            depth_scale: 0.001,
        };
        let keyframe = Keyframe::pack(header, &depth, &colour, 90).unwrap();
        let points = deproject(&keyframe, 1).unwrap();
        assert_eq!(points.len(), (width * height - 1) as usize);
        let m = pose_matrix(&keyframe.header.camera_pose);
        for p in &points {
            let world = m.transform_point3(Vec3::from_array(p.position));
            assert!((world.x - 3.0).abs() < 1e-4, "{world}");
            assert!(world.y.abs() < 2.0 && (world.z - 0.5).abs() < 1.5);
        }
        // The pixel left of the principal point is left of the camera (+y in the map).
        let first = m.transform_point3(Vec3::from_array(points[0].position));
        assert!(first.y > 0.0 && first.z > 0.5, "{first}");
        assert_eq!(deproject(&keyframe, 2).unwrap().len(), 4 * 3 - 1);
    }
}
