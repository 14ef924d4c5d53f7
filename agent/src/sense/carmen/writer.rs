//! CARMEN laser logs: the text format of the public SLAM benchmark logs, written here so that
//! simulated runs and real logs go through the same tools.

use crate::geom::Pose2;
use crate::sense::{LaserScan, Odometry};
use std::io::{self, Write};

/// Writes a CARMEN log: `PARAM` lines for the laser geometry, then `ODOM` and `FLASER` lines in
/// time order. Angles in the log are radians except the `PARAM` values CARMEN keeps in degrees.
pub struct CarmenWriter<W: Write> {
    out: W,
    host: String,
}

impl<W: Write> CarmenWriter<W> {
    /// A writer whose lines name `host` as their origin.
    pub fn new(out: W, host: &str) -> Self {
        Self {
            out,
            host: host.to_string(),
        }
    }

    /// Header comments and the laser's geometry: mount offset on the body (m, rad) and the scan's
    /// field of view and resolution (degrees, as CARMEN keeps them).
    pub fn header(
        &mut self,
        description: &str,
        laser_offset: Pose2,
        fov: f64,
        resolution: f64,
        range_max: f64,
    ) -> io::Result<()> {
        writeln!(self.out, "# CARMEN log written by the rescue agent")?;
        writeln!(self.out, "# {description}")?;
        writeln!(
            self.out,
            "# FLASER num_readings [range_readings] x y theta odom_x odom_y odom_theta ipc_timestamp ipc_hostname logger_timestamp"
        )?;
        writeln!(
            self.out,
            "# ODOM x y theta tv rv accel ipc_timestamp ipc_hostname logger_timestamp"
        )?;
        writeln!(
            self.out,
            "PARAM robot_frontlaser_offset {:.4}",
            laser_offset.x
        )?;
        writeln!(
            self.out,
            "PARAM robot_frontlaser_side_offset {:.4}",
            laser_offset.y
        )?;
        writeln!(
            self.out,
            "PARAM robot_frontlaser_angular_offset {:.6}",
            laser_offset.theta
        )?;
        writeln!(
            self.out,
            "PARAM laser_front_laser_fov {:.4}",
            fov.to_degrees()
        )?;
        writeln!(
            self.out,
            "PARAM laser_front_laser_resolution {:.6}",
            resolution.to_degrees()
        )?;
        writeln!(self.out, "PARAM robot_front_laser_max {range_max:.3}")
    }

    /// One `ODOM` line.
    pub fn odometry(&mut self, odometry: &Odometry) -> io::Result<()> {
        let p = odometry.pose;
        writeln!(
            self.out,
            "ODOM {:.6} {:.6} {:.6} {:.6} {:.6} 0.000000 {:.6} {} {:.6}",
            p.x,
            p.y,
            p.theta,
            odometry.linear_velocity,
            odometry.angular_velocity,
            odometry.time,
            self.host,
            odometry.time
        )
    }

    /// One `FLASER` line: the scan, the laser's pose by odometry and the odometry pose.
    pub fn laser(
        &mut self,
        scan: &LaserScan,
        laser_pose: Pose2,
        odometry: Pose2,
    ) -> io::Result<()> {
        write!(self.out, "FLASER {}", scan.ranges.len())?;
        for r in &scan.ranges {
            write!(self.out, " {r:.3}")?;
        }
        writeln!(
            self.out,
            " {:.6} {:.6} {:.6} {:.6} {:.6} {:.6} {:.6} {} {:.6}",
            laser_pose.x,
            laser_pose.y,
            laser_pose.theta,
            odometry.x,
            odometry.y,
            odometry.theta,
            scan.time,
            self.host,
            scan.time
        )
    }

    /// Flushes and returns the underlying writer.
    pub fn finish(mut self) -> io::Result<W> {
        self.out.flush()?;
        Ok(self.out)
    }
}
