//! A run as Foxglove opens it: channels in Foxglove's well-known schemas (JSON encoding), so
//! its 3D panel shows the map, the robot's path and transforms, the laser scans, the keyframes'
//! clouds and images and the victims without any set-up.
//!
//! Frames: `map` (the SLAM map), `base_link` (the robot, moved by `/tf`). Times are the robot's
//! clock.

use super::base64;
use crate::geom::{Pose2, Pose3};
use crate::mission::Mission;
use crate::robot_loop::keyframes::camera_pose;
use crate::slam::grid::{DECIDED, OccupancyGrid};
use anyhow::{Context, Result};
use glam::{DQuat, DVec3};
use proto::messages::LandmarkKind;
use serde_json::{Value, json};
use std::collections::BTreeMap;
use std::path::Path;

/// Every n-th pixel along rows and columns of a keyframe goes into its cloud.
const CLOUD_STRIDE: usize = 4;

/// A channel of the export: its topic and Foxglove schema name.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Channel {
    /// Topic.
    pub topic: &'static str,
    /// Foxglove schema.
    pub schema: &'static str,
}

/// The channels written, in order.
pub const CHANNELS: [Channel; 7] = [
    Channel {
        topic: "/tf",
        schema: "foxglove.FrameTransform",
    },
    Channel {
        topic: "/robot/pose",
        schema: "foxglove.PoseInFrame",
    },
    Channel {
        topic: "/scan",
        schema: "foxglove.LaserScan",
    },
    Channel {
        topic: "/map",
        schema: "foxglove.Grid",
    },
    Channel {
        topic: "/keyframes/cloud",
        schema: "foxglove.PointCloud",
    },
    Channel {
        topic: "/keyframes/image",
        schema: "foxglove.CompressedImage",
    },
    Channel {
        topic: "/victims",
        schema: "foxglove.SceneUpdate",
    },
];

fn time(seconds: f64) -> Value {
    let nanos = nanos(seconds);
    json!({ "sec": nanos / 1_000_000_000, "nsec": nanos % 1_000_000_000 })
}

fn nanos(seconds: f64) -> u64 {
    (seconds.max(0.0) * 1e9).round() as u64
}

fn vector(v: DVec3) -> Value {
    json!({ "x": v.x, "y": v.y, "z": v.z })
}

fn quaternion(q: DQuat) -> Value {
    json!({ "x": q.x, "y": q.y, "z": q.z, "w": q.w })
}

fn pose(p: &Pose3) -> Value {
    json!({ "position": vector(p.translation), "orientation": quaternion(p.rotation) })
}

fn planar(p: Pose2) -> Pose3 {
    Pose3::from_xyz_rpy(p.x, p.y, 0.0, 0.0, 0.0, p.theta)
}

/// JSON Schema of each well-known schema, as far as this export fills it.
fn schema(name: &str) -> Value {
    let number = json!({ "type": "number" });
    let time = json!({ "type": "object", "properties": { "sec": { "type": "integer" }, "nsec": { "type": "integer" } } });
    let vector3 =
        json!({ "type": "object", "properties": { "x": number, "y": number, "z": number } });
    let quaternion = json!({ "type": "object", "properties": { "x": number, "y": number, "z": number, "w": number } });
    let pose = json!({ "type": "object", "properties": { "position": vector3, "orientation": quaternion } });
    let bytes = json!({ "type": "string", "contentEncoding": "base64" });
    let fields = json!({ "type": "array", "items": { "type": "object", "properties": {
        "name": { "type": "string" }, "offset": { "type": "integer" }, "type": { "type": "integer" } } } });
    let colour = json!({ "type": "object", "properties": { "r": number, "g": number, "b": number, "a": number } });
    let properties = match name {
        "foxglove.FrameTransform" => json!({
            "timestamp": time, "parent_frame_id": { "type": "string" },
            "child_frame_id": { "type": "string" }, "translation": vector3, "rotation": quaternion }),
        "foxglove.PoseInFrame" => json!({
            "timestamp": time, "frame_id": { "type": "string" }, "pose": pose }),
        "foxglove.LaserScan" => json!({
            "timestamp": time, "frame_id": { "type": "string" }, "pose": pose,
            "start_angle": number, "end_angle": number,
            "ranges": { "type": "array", "items": { "type": ["number", "null"] } },
            "intensities": { "type": "array", "items": number } }),
        "foxglove.Grid" => json!({
            "timestamp": time, "frame_id": { "type": "string" }, "pose": pose,
            "column_count": { "type": "integer" },
            "cell_size": { "type": "object", "properties": { "x": number, "y": number } },
            "row_stride": { "type": "integer" }, "cell_stride": { "type": "integer" },
            "fields": fields, "data": bytes }),
        "foxglove.PointCloud" => json!({
            "timestamp": time, "frame_id": { "type": "string" }, "pose": pose,
            "point_stride": { "type": "integer" }, "fields": fields, "data": bytes }),
        "foxglove.CompressedImage" => json!({
            "timestamp": time, "frame_id": { "type": "string" }, "data": bytes,
            "format": { "type": "string" } }),
        "foxglove.SceneUpdate" => json!({
            "deletions": { "type": "array" },
            "entities": { "type": "array", "items": { "type": "object", "properties": {
                "timestamp": time, "frame_id": { "type": "string" }, "id": { "type": "string" },
                "lifetime": time, "frame_locked": { "type": "boolean" },
                "metadata": { "type": "array" },
                "spheres": { "type": "array", "items": { "type": "object", "properties": {
                    "pose": pose, "size": vector3, "color": colour } } },
                "texts": { "type": "array", "items": { "type": "object", "properties": {
                    "pose": pose, "billboard": { "type": "boolean" }, "font_size": number,
                    "scale_invariant": { "type": "boolean" }, "color": colour,
                    "text": { "type": "string" } } } } } } } }),
        _ => json!({}),
    };
    json!({ "title": name, "type": "object", "properties": properties })
}

/// Numeric types of Foxglove's packed fields.
const UINT8: u8 = 1;
const INT8: u8 = 2;
const FLOAT32: u8 = 7;

/// The map as a Foxglove grid of int8 occupancy (−1 unknown, 0 free, 100 occupied, as ROS has
/// it), rows from the map's bottom edge up.
fn grid(map: &OccupancyGrid, stamp: f64) -> Value {
    let ((x0, y0), (x1, y1)) = map.cell_bounds().unwrap_or(((0, 0), (0, 0)));
    let (columns, rows) = ((x1 - x0 + 1) as usize, (y1 - y0 + 1) as usize);
    let mut data = Vec::with_capacity(columns * rows);
    for y in y0..=y1 {
        for x in x0..=x1 {
            // As the map_server export and the GeoTIFF decide a cell.
            let l = map.log_odds((x, y));
            let value: i8 = if l > DECIDED {
                100
            } else if l < -DECIDED {
                0
            } else {
                -1
            };
            data.push(value as u8);
        }
    }
    let r = map.resolution();
    let origin = Pose3::from_xyz_rpy(f64::from(x0) * r, f64::from(y0) * r, 0.0, 0.0, 0.0, 0.0);
    json!({
        "timestamp": time(stamp), "frame_id": "map", "pose": pose(&origin),
        "column_count": columns, "cell_size": { "x": r, "y": r },
        "row_stride": columns, "cell_stride": 1,
        "fields": [{ "name": "occupancy", "offset": 0, "type": INT8 }],
        "data": base64(&data),
    })
}

/// Writes `mission` to `path` as a Foxglove-ready MCAP; how many messages it holds.
pub fn write(mission: &Mission, path: &Path) -> Result<usize> {
    let file = crate::files::AtomicFile::create(path)?;
    let mut writer = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .create(file)
        .with_context(|| format!("cannot start {}", path.display()))?;
    let mut ids = BTreeMap::new();
    for c in CHANNELS {
        let text = serde_json::to_vec(&schema(c.schema)).context("a schema")?;
        let schema_id = writer.add_schema(c.schema, "jsonschema", &text)?;
        let channel = writer.add_channel(schema_id, c.topic, "json", &BTreeMap::new())?;
        ids.insert(c.topic, channel);
    }
    // Messages sorted by time across channels, as players expect.
    let mut messages: Vec<(f64, &'static str, Value)> = Vec::new();
    for &(t, p) in &mission.trajectory {
        let base = planar(p);
        messages.push((
            t,
            "/tf",
            json!({ "timestamp": time(t), "parent_frame_id": "map", "child_frame_id": "base_link",
                    "translation": vector(base.translation), "rotation": quaternion(base.rotation) }),
        ));
        messages.push((
            t,
            "/robot/pose",
            json!({ "timestamp": time(t), "frame_id": "map", "pose": pose(&base) }),
        ));
    }
    for s in &mission.scans {
        let scan = &s.scan;
        let ranges: Vec<Value> = (0..scan.ranges.len())
            .map(|i| {
                if scan.is_valid(i) {
                    // To the millimetre: below any laser's noise, and half the JSON.
                    json!((f64::from(scan.ranges[i]) * 1000.0).round() / 1000.0)
                } else {
                    // No return: JSON has no NaN.
                    Value::Null
                }
            })
            .collect();
        let last = scan.bearing(scan.ranges.len().saturating_sub(1));
        messages.push((
            scan.time,
            "/scan",
            json!({ "timestamp": time(scan.time), "frame_id": "base_link", "pose": pose(&planar(s.mount)),
                    "start_angle": scan.angle_min, "end_angle": last, "ranges": ranges, "intensities": [] }),
        ));
    }
    let start = mission.trajectory.first().map_or(0.0, |t| t.0);
    if let Some(map) = &mission.map {
        // The final map, from the start: the run's best knowledge over its whole timeline.
        messages.push((start, "/map", grid(map, start)));
    }
    for k in mission.keyframes.iter().filter(|k| k.frame.sizes_agree()) {
        let camera: Pose3 = camera_pose(k.robot, k.camera_in_base).into();
        let f = &k.frame;
        let i = &f.intrinsics;
        let mut data = Vec::new();
        for v in (0..i.height as usize).step_by(CLOUD_STRIDE) {
            for u in (0..i.width as usize).step_by(CLOUD_STRIDE) {
                let index = v * i.width as usize + u;
                let z = f64::from(f.depth[index]);
                if !(z.is_finite() && z > 0.0) {
                    continue;
                }
                let local = DVec3::new(
                    (u as f64 - i.cx) / i.fx * z,
                    (v as f64 - i.cy) / i.fy * z,
                    z,
                );
                let p = camera.transform_point(local).as_vec3();
                for c in p.to_array() {
                    data.extend_from_slice(&c.to_le_bytes());
                }
                data.extend_from_slice(&f.rgb[index]);
                data.push(255);
            }
        }
        messages.push((
            f.time,
            "/keyframes/cloud",
            json!({ "timestamp": time(f.time), "frame_id": "map", "pose": pose(&Pose3::from_xyz_rpy(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)),
                    "point_stride": 16,
                    "fields": [
                        { "name": "x", "offset": 0, "type": FLOAT32 },
                        { "name": "y", "offset": 4, "type": FLOAT32 },
                        { "name": "z", "offset": 8, "type": FLOAT32 },
                        { "name": "red", "offset": 12, "type": UINT8 },
                        { "name": "green", "offset": 13, "type": UINT8 },
                        { "name": "blue", "offset": 14, "type": UINT8 },
                        { "name": "alpha", "offset": 15, "type": UINT8 }],
                    "data": base64(&data) }),
        ));
        let rgb: Vec<u8> = f.rgb.iter().flatten().copied().collect();
        if let Some(img) = image::RgbImage::from_raw(i.width, i.height, rgb) {
            let mut jpeg = Vec::new();
            img.write_to(
                &mut std::io::Cursor::new(&mut jpeg),
                image::ImageFormat::Jpeg,
            )
            .context("a keyframe's image")?;
            messages.push((
                f.time,
                "/keyframes/image",
                json!({ "timestamp": time(f.time), "frame_id": format!("keyframe_{}", k.id),
                        "data": base64(&jpeg), "format": "jpeg" }),
            ));
        }
    }
    // Each victim appears when it was found, as the run ended with it.
    for l in mission
        .landmarks
        .iter()
        .filter(|l| l.kind == LandmarkKind::Victim)
    {
        let at = Pose3::from_xyz_rpy(
            l.position.x,
            l.position.y,
            l.position.z + 0.15,
            0.0,
            0.0,
            0.0,
        );
        let label = Pose3::from_xyz_rpy(
            l.position.x,
            l.position.y,
            l.position.z + 0.6,
            0.0,
            0.0,
            0.0,
        );
        let entity = json!({
            "timestamp": time(l.created), "frame_id": "map", "id": format!("victim-{}", l.id),
            "lifetime": time(0.0), "frame_locked": false,
            "metadata": [
                { "key": "status", "value": super::victims::state_name(l.victim_state) },
                { "key": "note", "value": l.note },
                { "key": "evidence", "value": l.evidence.iter().map(u64::to_string).collect::<Vec<_>>().join(" ") }],
            "arrows": [], "cubes": [], "cylinders": [], "lines": [], "triangles": [], "models": [],
            "spheres": [{ "pose": pose(&at), "size": vector(DVec3::splat(0.3)),
                          "color": { "r": 0.86, "g": 0.08, "b": 0.08, "a": 0.9 } }],
            "texts": [{ "pose": pose(&label), "billboard": true, "font_size": 14.0,
                        "scale_invariant": true, "color": { "r": 1.0, "g": 1.0, "b": 1.0, "a": 1.0 },
                        "text": format!("victim {}", l.id) }],
        });
        messages.push((
            l.created,
            "/victims",
            json!({ "deletions": [], "entities": [entity] }),
        ));
    }
    messages.sort_by(|a, b| a.0.total_cmp(&b.0));
    for (sequence, (t, topic, message)) in (1u32..).zip(&messages) {
        let bytes = serde_json::to_vec(message).context("a message")?;
        writer.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: ids[topic],
                sequence,
                log_time: nanos(*t),
                publish_time: nanos(*t),
            },
            &bytes,
        )?;
    }
    writer
        .finish()
        .with_context(|| format!("cannot finish {}", path.display()))?;
    writer.into_inner().commit()?;
    Ok(messages.len())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::Pose2;
    use crate::mission::{MissionKeyframe, MissionScan};
    use crate::sense::{ArmState, CameraIntrinsics, LaserScan, RgbdFrame};
    use crate::slam::grid::LogOdds;
    use glam::DVec2;
    use proto::geometry::Point3;
    use proto::messages::{Landmark, VictimState};
    use std::collections::BTreeMap;

    fn mission() -> Mission {
        let mut map = OccupancyGrid::new(0.05);
        let model = LogOdds::default();
        for k in 0..90 {
            let a = k as f64 / 90.0 * std::f64::consts::TAU;
            map.integrate_beam(DVec2::ZERO, DVec2::from_angle(a) * 1.5, true, &model);
        }
        let pose = |t: f64| Pose2 {
            x: 0.1 * t,
            y: 0.0,
            theta: 0.05 * t,
        };
        let scans = (0..10)
            .map(|i| MissionScan {
                scan: LaserScan {
                    time: f64::from(i) * 0.1,
                    angle_min: -1.0,
                    angle_increment: 0.5,
                    range_min: 0.1,
                    range_max: 10.0,
                    time_increment: 0.0,
                    ranges: vec![1.0, 2.0, 10.0, f32::NAN, 3.0],
                },
                mount: Pose2::default(),
                tracker: pose(f64::from(i) * 0.1),
            })
            .collect();
        let intrinsics = CameraIntrinsics {
            fx: 10.0,
            fy: 10.0,
            cx: 4.0,
            cy: 3.0,
            width: 8,
            height: 6,
        };
        let frame = RgbdFrame {
            time: 0.5,
            intrinsics,
            depth: vec![2.0; 48],
            rgb: vec![[10, 200, 30]; 48],
            arm: ArmState {
                time: 0.5,
                joints: [0.0; 4],
            },
        };
        Mission {
            map: Some(map),
            trajectory: (0..10)
                .map(|i| (f64::from(i) * 0.1, pose(f64::from(i) * 0.1)))
                .collect(),
            scans,
            landmarks: vec![Landmark {
                id: 3,
                revision: 2,
                kind: LandmarkKind::Victim,
                position: Point3 {
                    x: 1.0,
                    y: 0.5,
                    z: 0.0,
                },
                victim_state: VictimState::Unconscious,
                note: "under the table".into(),
                author: "agent".into(),
                created: 0.7,
                evidence: vec![1],
            }],
            keyframes: vec![MissionKeyframe {
                id: 1,
                frame: Box::new(frame),
                camera_in_base: Pose3::from_xyz_rpy(0.0, 0.0, 0.5, 0.0, 0.0, 0.0),
                robot: pose(0.5),
                scan: None,
            }],
            start_time: 0.0,
            end_time: 1.0,
        }
    }

    /// The checks of `mcap doctor`, through the mcap crate's reader: a summary with every
    /// channel's schema, every message on a known channel and in time order, the chunk indexes
    /// giving the same messages as a plain read, and the statistics agreeing with both.
    #[test]
    fn the_export_is_a_sound_mcap_in_foxgloves_schemas() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run.mcap");
        let mission = mission();
        let written = write(&mission, &path).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let summary = mcap::Summary::read(&bytes)
            .unwrap()
            .expect("a summary section");
        let stats = summary.stats.as_ref().expect("statistics");
        assert_eq!(stats.message_count as usize, written);
        assert_eq!(summary.channels.len(), CHANNELS.len());
        for c in CHANNELS {
            let channel = summary
                .channels
                .values()
                .find(|ch| ch.topic == c.topic)
                .unwrap_or_else(|| panic!("{} missing", c.topic));
            let schema = channel.schema.as_ref().expect("a schema");
            assert_eq!(schema.name, c.schema);
            assert_eq!(schema.encoding, "jsonschema");
            assert_eq!(channel.message_encoding, "json");
            let parsed: Value = serde_json::from_slice(&schema.data).unwrap();
            assert_eq!(parsed["type"], "object");
        }
        let mut per_topic: BTreeMap<String, Vec<Value>> = BTreeMap::new();
        let mut last_time = 0;
        let mut streamed = 0;
        for m in mcap::MessageStream::new(&bytes).unwrap() {
            let m = m.unwrap();
            assert!(summary.channels.contains_key(&m.channel.id));
            assert!(m.log_time >= last_time, "messages in time order");
            last_time = m.log_time;
            streamed += 1;
            per_topic
                .entry(m.channel.topic.clone())
                .or_default()
                .push(serde_json::from_slice(&m.data).unwrap());
        }
        assert_eq!(streamed, written);
        // The chunk indexes lead to the same messages.
        let mut indexed = 0;
        for chunk in &summary.chunk_indexes {
            let index = summary.read_message_indexes(&bytes, chunk).unwrap();
            for (channel, entries) in index {
                for entry in entries {
                    let m = summary.seek_message(&bytes, chunk, &entry).unwrap();
                    assert_eq!(m.channel.id, channel.id);
                    assert_eq!(m.log_time, entry.log_time);
                    indexed += 1;
                }
            }
        }
        assert_eq!(indexed, written);
        for (topic, count) in [("/tf", 10), ("/robot/pose", 10), ("/scan", 10), ("/map", 1)] {
            assert_eq!(per_topic[topic].len(), count, "{topic}");
        }
        let scan = &per_topic["/scan"][0];
        assert_eq!(scan["ranges"].as_array().unwrap().len(), 5);
        assert!(
            scan["ranges"][2].is_null() && scan["ranges"][3].is_null(),
            "no returns"
        );
        assert_eq!(scan["end_angle"], 1.0);
        let grid = &per_topic["/map"][0];
        let cells = grid["column_count"].as_u64().unwrap() as usize;
        let data_len = grid["data"].as_str().unwrap().len() / 4 * 3;
        assert!(
            data_len >= cells && data_len % cells <= 2,
            "rows of whole cells"
        );
        let cloud = &per_topic["/keyframes/cloud"][0];
        let points = cloud["data"].as_str().unwrap().len() / 4 * 3 / 16;
        assert_eq!(points, 4, "every 4th pixel of an 8×6 frame");
        let image = &per_topic["/keyframes/image"][0];
        assert_eq!(image["format"], "jpeg");
        assert!(
            image["data"].as_str().unwrap().starts_with("/9j/"),
            "a JPEG's start"
        );
        let victim = &per_topic["/victims"][0]["entities"][0];
        assert_eq!(victim["id"], "victim-3");
        assert_eq!(victim["metadata"][0]["value"], "unconscious");
        let tf = &per_topic["/tf"][9];
        assert!((tf["translation"]["x"].as_f64().unwrap() - 0.09).abs() < 1e-9);
    }
}
