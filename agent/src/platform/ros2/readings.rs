//! What a ROS 2 robot's IMU, camera and arm messages say, as the loop's readings. Each refuses,
//! in words naming what is wrong, what it cannot read: the caller counts it as bad input on
//! the topic it came from.

use crate::ros2_node::msgs::{CameraInfo, Image, Imu as ImuMessage, JointState};
use crate::sense::{CameraIntrinsics, Imu};

/// Standard gravity (m/s²): an IMU at rest reads this much upward specific force.
const GRAVITY: f64 = 9.806_65;

/// An IMU reading at `time` (s, our clock): roll and pitch from its orientation, or, where it
/// gives none (REP 145: the orientation covariance's first element -1), from the gravity its
/// accelerometers feel; the yaw rate from its gyro.
pub fn imu(m: &ImuMessage, time: f64) -> Result<Imu, String> {
    let yaw_rate = m.angular_velocity[2];
    if !yaw_rate.is_finite() {
        return Err("a turn rate that is not finite".into());
    }
    let [x, y, z, w] = m.orientation;
    let norm = (x * x + y * y + z * z + w * w).sqrt();
    let (roll, pitch) = if m.orientation_covariance[0] != -1.0 && norm.is_finite() && norm > 0.5 {
        let (x, y, z, w) = (x / norm, y / norm, z / norm, w / norm);
        let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
        let pitch = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin();
        (roll, pitch)
    } else {
        let [ax, ay, az] = m.linear_acceleration;
        let felt = (ax * ax + ay * ay + az * az).sqrt();
        if !felt.is_finite() || !(0.5 * GRAVITY..=1.5 * GRAVITY).contains(&felt) {
            return Err(format!(
                "no orientation, and accelerations of {felt:.1} m/s² to find the vertical from"
            ));
        }
        (ay.atan2(az), (-ax).atan2(ay.hypot(az)))
    };
    Ok(Imu {
        time,
        roll,
        pitch,
        yaw_rate,
    })
}

/// One colour pixel's bytes as RGB.
type ColourPixel = fn(&[u8]) -> [u8; 3];

/// One depth pixel's bytes (big-endian or not) as metres.
type DepthPixel = fn(&[u8], bool) -> f32;

/// How an image's pixels are laid out.
struct Layout {
    /// Bytes per pixel.
    bytes: usize,
}

/// Why the image cannot be read, if it cannot: a size its encoding and data do not bear out.
fn check(image: &Image, layout: &Layout) -> Result<(), String> {
    let (width, height) = (image.width as usize, image.height as usize);
    if width == 0 || height == 0 {
        return Err(format!("an image of {width}×{height} pixels"));
    }
    let row = width * layout.bytes;
    let step = image.step as usize;
    if step < row {
        return Err(format!(
            "a row step of {step} bytes, short of the {row} that {width} {} pixels take",
            image.encoding
        ));
    }
    let need = step * height;
    if image.data.len() < need {
        return Err(format!(
            "an image of {} bytes, not the {need} its size ({width}×{height}, step {step}) and \
             encoding ({}) make",
            image.data.len(),
            image.encoding
        ));
    }
    Ok(())
}

/// The rows of `image`, each `width × bytes` long.
fn rows<'a>(image: &'a Image, layout: &Layout) -> impl Iterator<Item = &'a [u8]> {
    let row = image.width as usize * layout.bytes;
    image
        .data
        .chunks(image.step as usize)
        .take(image.height as usize)
        .map(move |r| &r[..row])
}

/// A colour image's pixels as RGB: `rgb8`, `bgr8`, `rgba8`, `bgra8` or `mono8`.
pub fn colour(image: &Image) -> Result<Vec<[u8; 3]>, String> {
    let (bytes, order): (usize, ColourPixel) = match image.encoding.as_str() {
        "rgb8" => (3, |p| [p[0], p[1], p[2]]),
        "bgr8" => (3, |p| [p[2], p[1], p[0]]),
        "rgba8" => (4, |p| [p[0], p[1], p[2]]),
        "bgra8" => (4, |p| [p[2], p[1], p[0]]),
        "mono8" => (1, |p| [p[0]; 3]),
        other => {
            return Err(format!(
                "a colour image in {other}, not rgb8, bgr8, rgba8, bgra8 or mono8"
            ));
        }
    };
    let layout = Layout { bytes };
    check(image, &layout)?;
    Ok(rows(image, &layout)
        .flat_map(|r| r.chunks_exact(bytes).map(order))
        .collect())
}

/// A depth image's depths along the optical axis (m; 0 where there is none): `16UC1` (or
/// `mono16`) in millimetres, as most RGB-D drivers give it, or `32FC1` in metres.
pub fn depth(image: &Image) -> Result<Vec<f32>, String> {
    let big = image.is_bigendian != 0;
    let (bytes, value): (usize, DepthPixel) = match image.encoding.as_str() {
        "16UC1" | "mono16" => (2, |p, big| {
            let raw = [p[0], p[1]];
            let mm = if big {
                u16::from_be_bytes(raw)
            } else {
                u16::from_le_bytes(raw)
            };
            f32::from(mm) * 1e-3
        }),
        "32FC1" => (4, |p, big| {
            let raw = [p[0], p[1], p[2], p[3]];
            let m = if big {
                f32::from_be_bytes(raw)
            } else {
                f32::from_le_bytes(raw)
            };
            if m.is_finite() && m > 0.0 { m } else { 0.0 }
        }),
        other => {
            return Err(format!(
                "a depth image in {other}, not 16UC1 (mm), mono16 or 32FC1 (m)"
            ));
        }
    };
    let layout = Layout { bytes };
    check(image, &layout)?;
    Ok(rows(image, &layout)
        .flat_map(|r| r.chunks_exact(bytes).map(|p| value(p, big)))
        .collect())
}

/// The pinhole intrinsics a camera's `CameraInfo` gives (from its matrix K).
pub fn intrinsics(info: &CameraInfo) -> Result<CameraIntrinsics, String> {
    let [fx, _, cx, _, fy, cy, ..] = info.k;
    let positive = |v: f64| v.is_finite() && v > 0.0;
    if info.width == 0 || info.height == 0 {
        return Err(format!(
            "camera info for {}×{} images",
            info.width, info.height
        ));
    }
    if !(positive(fx) && positive(fy) && cx.is_finite() && cy.is_finite()) {
        return Err(format!(
            "camera info whose K gives fx {fx}, fy {fy}, cx {cx}, cy {cy}: no camera"
        ));
    }
    Ok(CameraIntrinsics {
        width: info.width,
        height: info.height,
        fx,
        fy,
        cx,
        cy,
    })
}

/// The arm's four joint angles (rad, base to wrist) in a `JointState`: those named `names`
/// where they are given, else the message's first four.
pub fn arm_joints(m: &JointState, names: Option<&[String; 4]>) -> Result<[f64; 4], String> {
    let mut joints = [0.0; 4];
    for (k, joint) in joints.iter_mut().enumerate() {
        let index = match names {
            Some(names) => m
                .name
                .iter()
                .position(|n| *n == names[k])
                .ok_or_else(|| format!("no joint named {}", names[k]))?,
            None => k,
        };
        *joint = *m
            .position
            .get(index)
            .ok_or_else(|| format!("{} joint positions, where the arm has 4", m.position.len()))?;
        if !joint.is_finite() {
            return Err(format!("joint {index} at {joint}"));
        }
    }
    Ok(joints)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn image(encoding: &str, width: u32, height: u32, step: u32, data: Vec<u8>) -> Image {
        Image {
            width,
            height,
            encoding: encoding.into(),
            step,
            data,
            ..Image::default()
        }
    }

    #[test]
    fn colour_is_read_in_each_byte_order_and_row_padding_is_skipped() {
        // 2 × 2 pixels of bgr8 in rows padded to 8 bytes.
        let data = vec![
            1, 2, 3, 4, 5, 6, 0, 0, //
            7, 8, 9, 10, 11, 12, 0, 0,
        ];
        let rgb = colour(&image("bgr8", 2, 2, 8, data)).unwrap();
        assert_eq!(rgb, vec![[3, 2, 1], [6, 5, 4], [9, 8, 7], [12, 11, 10]]);
        let rgba = colour(&image("rgba8", 1, 1, 4, vec![9, 8, 7, 255])).unwrap();
        assert_eq!(rgba, vec![[9, 8, 7]]);
    }

    #[test]
    fn an_image_whose_size_does_not_match_its_encoding_is_refused_by_name() {
        // 2 × 2 rgb8 needs 12 bytes; 8 came.
        let e = colour(&image("rgb8", 2, 2, 6, vec![0; 8])).unwrap_err();
        assert!(
            e.contains("8 bytes") && e.contains("12") && e.contains("rgb8"),
            "{e}"
        );
        let e = colour(&image("rgb8", 4, 1, 6, vec![0; 12])).unwrap_err();
        assert!(e.contains("row step of 6"), "{e}");
        let e = depth(&image("rgb8", 1, 1, 3, vec![0; 3])).unwrap_err();
        assert!(e.contains("depth image in rgb8"), "{e}");
        let e = colour(&image("yuv422", 1, 1, 2, vec![0; 2])).unwrap_err();
        assert!(e.contains("yuv422"), "{e}");
    }

    #[test]
    fn depth_is_in_metres_from_millimetres_or_metres_and_no_return_is_zero() {
        let mm = depth(&image("16UC1", 2, 1, 4, vec![0xe8, 0x03, 0, 0])).unwrap();
        assert_eq!(mm, vec![1.0, 0.0]);
        let mut big = image("16UC1", 1, 1, 2, vec![0x03, 0xe8]);
        big.is_bigendian = 1;
        assert_eq!(depth(&big).unwrap(), vec![1.0]);
        let mut metres = 2.5f32.to_le_bytes().to_vec();
        metres.extend(f32::NAN.to_le_bytes());
        assert_eq!(
            depth(&image("32FC1", 2, 1, 8, metres)).unwrap(),
            vec![2.5, 0.0]
        );
    }

    #[test]
    fn roll_and_pitch_come_from_the_orientation_or_else_from_gravity() {
        let (roll, pitch) = (0.1f64, -0.2f64);
        let q = glam::DQuat::from_euler(glam::EulerRot::ZYX, 0.7, pitch, roll);
        let with = ImuMessage {
            orientation: [q.x, q.y, q.z, q.w],
            angular_velocity: [0.0, 0.0, 0.3],
            ..ImuMessage::default()
        };
        let r = imu(&with, 2.0).unwrap();
        assert!(
            (r.roll - roll).abs() < 1e-9 && (r.pitch - pitch).abs() < 1e-9,
            "{r:?}"
        );
        assert_eq!((r.time, r.yaw_rate), (2.0, 0.3));
        // No orientation: the body pitched nose down by 0.2 rad feels gravity forward.
        let mut without = ImuMessage {
            linear_acceleration: [-GRAVITY * 0.2f64.sin(), 0.0, GRAVITY * 0.2f64.cos()],
            ..ImuMessage::default()
        };
        without.orientation_covariance[0] = -1.0;
        let r = imu(&without, 0.0).unwrap();
        assert!((r.pitch - 0.2).abs() < 1e-9 && r.roll.abs() < 1e-9, "{r:?}");
        without.linear_acceleration = [0.0; 3];
        assert!(imu(&without, 0.0).unwrap_err().contains("vertical"));
        without.angular_velocity[2] = f64::NAN;
        assert!(imu(&without, 0.0).unwrap_err().contains("turn rate"));
    }

    #[test]
    fn the_arms_joints_are_found_by_name_or_taken_in_order() {
        let m = JointState {
            name: ["wheel", "j1", "j2", "j3", "j4"].map(String::from).to_vec(),
            position: vec![9.0, 0.1, 0.2, 0.3, 0.4],
            ..JointState::default()
        };
        let names = ["j1", "j2", "j3", "j4"].map(String::from);
        assert_eq!(arm_joints(&m, Some(&names)).unwrap(), [0.1, 0.2, 0.3, 0.4]);
        assert_eq!(arm_joints(&m, None).unwrap(), [9.0, 0.1, 0.2, 0.3]);
        let wrong = ["j1", "j2", "j3", "elbow"].map(String::from);
        assert!(arm_joints(&m, Some(&wrong)).unwrap_err().contains("elbow"));
        let short = JointState {
            position: vec![0.0; 2],
            ..JointState::default()
        };
        assert!(arm_joints(&short, None).unwrap_err().contains("2 joint"));
        let info = CameraInfo {
            width: 640,
            height: 480,
            k: [525.0, 0.0, 319.5, 0.0, 525.0, 239.5, 0.0, 0.0, 1.0],
            ..CameraInfo::default()
        };
        assert_eq!(
            intrinsics(&info).unwrap(),
            CameraIntrinsics::kinect(640, 480)
        );
        assert!(intrinsics(&CameraInfo::default()).is_err());
    }
}
