//! A ROS 2 bag of a run's laser and odometry, as `ros2 bag record` writes one by default since
//! Iron (one MCAP file, CDR messages, `ros2msg` schemas): `/scan`, `/odom` and the laser's
//! mount on `/tf_static`, so a simulated run is read back as a real robot's bag is, beam timing
//! included.

use crate::files::{AtomicFile, FileError};
use crate::geom::Pose2;
use crate::ros2_node::convert;
use crate::sense::ros2::bag::TF_STATIC;
use crate::sense::ros2::msgs::{
    LASER_SCAN, LASER_SCAN_DEFINITION, ODOMETRY, ODOMETRY_DEFINITION, TF_MESSAGE,
    TF_MESSAGE_DEFINITION, TfMessage,
};
use crate::sense::{LaserScan, Odometry};
use mcap::records::MessageHeader;
use std::collections::BTreeMap;
use std::path::Path;
use thiserror::Error;

/// The laser's frame.
pub const LASER_FRAME: &str = "laser";

/// Why the bag could not be written.
#[derive(Debug, Error)]
pub enum BagWriteError {
    /// The file.
    #[error(transparent)]
    File(#[from] FileError),
    /// The MCAP writer.
    #[error("{path}: {reason}")]
    Mcap {
        /// The bag.
        path: String,
        /// What went wrong.
        reason: String,
    },
}

/// A bag being written: under a temporary name until [`BagWriter::finish`].
pub struct BagWriter {
    writer: mcap::Writer<AtomicFile>,
    path: String,
    scan: u16,
    odometry: u16,
    sequence: u32,
}

impl BagWriter {
    /// Starts `path`, the laser mounted at `mount` on `base_link` (written at once on
    /// `/tf_static`, as a robot's static transform publisher does).
    pub fn create(path: &Path, mount: Pose2) -> Result<Self, BagWriteError> {
        let name = path.display().to_string();
        let fail = |e: mcap::McapError| BagWriteError::Mcap {
            path: name.clone(),
            reason: e.to_string(),
        };
        let file = AtomicFile::create(path)?;
        let mut writer = mcap::WriteOptions::new()
            .profile("ros2")
            .compression(Some(mcap::Compression::Zstd))
            .create(file)
            .map_err(fail)?;
        let none = BTreeMap::new();
        let schema = |w: &mut mcap::Writer<AtomicFile>, name: &str, definition: &str| {
            w.add_schema(name, "ros2msg", definition.as_bytes())
        };
        let scan_schema = schema(&mut writer, LASER_SCAN, LASER_SCAN_DEFINITION).map_err(fail)?;
        let odom_schema = schema(&mut writer, ODOMETRY, ODOMETRY_DEFINITION).map_err(fail)?;
        let tf_schema = schema(&mut writer, TF_MESSAGE, TF_MESSAGE_DEFINITION).map_err(fail)?;
        let scan = writer
            .add_channel(scan_schema, "/scan", "cdr", &none)
            .map_err(fail)?;
        let odometry = writer
            .add_channel(odom_schema, "/odom", "cdr", &none)
            .map_err(fail)?;
        let tf = writer
            .add_channel(tf_schema, TF_STATIC, "cdr", &none)
            .map_err(fail)?;
        let mut bag = Self {
            writer,
            path: name,
            scan,
            odometry,
            sequence: 0,
        };
        let mount = TfMessage {
            transforms: vec![convert::transform(
                "base_link",
                LASER_FRAME,
                mount,
                convert::stamp(0.0),
            )],
        };
        bag.put(tf, 0.0, &mount.encode())?;
        Ok(bag)
    }

    fn put(&mut self, channel_id: u16, time: f64, data: &[u8]) -> Result<(), BagWriteError> {
        let log_time = (time.max(0.0) * 1e9).round() as u64;
        self.sequence += 1;
        let header = MessageHeader {
            channel_id,
            sequence: self.sequence,
            log_time,
            publish_time: log_time,
        };
        self.writer
            .write_to_known_channel(&header, data)
            .map_err(|e| BagWriteError::Mcap {
                path: self.path.clone(),
                reason: e.to_string(),
            })
    }

    /// One scan, stamped and logged at its time; `scan_time` is the time of a turn (s).
    pub fn scan(&mut self, scan: &LaserScan, scan_time: f64) -> Result<(), BagWriteError> {
        let message = convert::laser_scan(scan, LASER_FRAME, convert::stamp(scan.time), scan_time);
        self.put(self.scan, scan.time, &message.encode())
    }

    /// One odometry message.
    pub fn odometry(&mut self, odometry: &Odometry) -> Result<(), BagWriteError> {
        let message = convert::odometry(odometry, convert::stamp(odometry.time));
        self.put(self.odometry, odometry.time, &message.encode())
    }

    /// Writes the index and puts the bag in its place.
    pub fn finish(mut self) -> Result<(), BagWriteError> {
        let path = self.path.clone();
        self.writer.finish().map_err(|e| BagWriteError::Mcap {
            path,
            reason: e.to_string(),
        })?;
        let file = self.writer.into_inner();
        file.commit()?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sense::ros2::bag::read_bag;
    use crate::sense::ros2::laser_log::laser_log;

    #[test]
    fn a_written_bag_reads_back_with_its_beam_timing_odometry_and_mount() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bag.mcap");
        let mount = Pose2::new(0.12, -0.02, 0.1);
        let mut bag = BagWriter::create(&path, mount).unwrap();
        assert!(!path.exists(), "under a temporary name until finished");
        for i in 0..3 {
            let scan = LaserScan {
                time: 1.0 + 0.2 * i as f64,
                angle_min: -std::f64::consts::PI,
                angle_increment: std::f64::consts::TAU / 4.0,
                range_min: 0.0,
                range_max: 100.0,
                time_increment: 0.05,
                ranges: vec![1.0, f32::NAN, 2.5, 3.0],
            };
            bag.scan(&scan, 0.2).unwrap();
            bag.odometry(&Odometry {
                time: 1.0 + 0.2 * i as f64,
                pose: Pose2::new(0.1 * i as f64, 0.0, 0.0),
                linear_velocity: 0.5,
                angular_velocity: 0.0,
            })
            .unwrap();
        }
        bag.finish().unwrap();
        let read = read_bag(&path, "/scan", Some("/odom")).unwrap();
        assert_eq!((read.scans.len(), read.odometry.len()), (3, 3));
        assert!(read.damage.is_none());
        let log = laser_log(&read, None);
        let lasers: Vec<_> = log.lasers().collect();
        assert_eq!(lasers.len(), 3);
        let first = &lasers[0];
        assert!((first.scan.time - 1.0).abs() < 1e-9);
        assert!(
            (first.scan.time_increment - 0.05).abs() < 1e-9,
            "the beams' timing survives"
        );
        assert!(first.scan.ranges[1].is_nan() && first.scan.ranges[3] == 3.0);
        assert!(first.mount.position().distance(mount.position()) < 1e-9);
        assert!(
            (first.mount.theta - 0.1).abs() < 1e-9,
            "the mount from /tf_static"
        );
    }
}
