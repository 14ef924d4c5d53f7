//! Streaming reader of CARMEN logs: `FLASER`, `RLASER`, `ROBOTLASER1`, `ODOM`, `PARAM`, `SYNC`,
//! `TRUEPOS` and comments. Lines of other message kinds are counted and passed over; a malformed
//! line is an error naming the file, the line and the field.

use crate::geom::Pose2;
use crate::sense::{LaserScan, Odometry};
use std::fmt;
use std::io::BufRead;

/// Which laser a scan came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LaserKind {
    /// `FLASER`: the front laser.
    Front,
    /// `RLASER`: the rear laser.
    Rear,
    /// `ROBOTLASER1`: a laser message carrying its own geometry.
    Robot,
}

/// One laser line.
#[derive(Clone, Debug, PartialEq)]
pub struct LaserRecord {
    /// Which laser.
    pub kind: LaserKind,
    /// The scan, with its time (the `ipc_timestamp`).
    pub scan: LaserScan,
    /// The `ipc_timestamp` exactly as written, for output that must match it digit for digit.
    pub stamp: String,
    /// The laser's pose as logged (odometry frame).
    pub laser_pose: Pose2,
    /// The robot's odometry pose as logged.
    pub odometry: Pose2,
    /// The laser's mount on the robot (from the line itself, or from `PARAM` offsets).
    pub mount: Pose2,
}

/// A `TRUEPOS` line: a true pose with the odometry pose at that time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TruePose {
    /// Time (s).
    pub time: f64,
    /// True pose.
    pub pose: Pose2,
    /// Odometry pose.
    pub odometry: Pose2,
}

/// One meaningful line of a log.
#[derive(Clone, Debug, PartialEq)]
pub enum CarmenRecord {
    /// A laser scan.
    Laser(Box<LaserRecord>),
    /// Wheel odometry.
    Odometry(Odometry),
    /// A true pose.
    TruePose(TruePose),
    /// A `SYNC` mark.
    Sync(String),
    /// A parameter (`PARAM name value`).
    Param(String, String),
}

/// A malformed line.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CarmenError {
    /// The log.
    pub file: String,
    /// 1-based line number (0: not about one line).
    pub line: usize,
    /// The field at fault, e.g. `FLASER range 17`.
    pub field: String,
    /// What is wrong.
    pub message: String,
}

impl fmt::Display for CarmenError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.field.is_empty() {
            write!(f, "{}:{}: {}", self.file, self.line, self.message)
        } else {
            write!(
                f,
                "{}:{}: field `{}`: {}",
                self.file, self.line, self.field, self.message
            )
        }
    }
}

impl std::error::Error for CarmenError {}

/// Laser geometry learnt from `PARAM` lines, applied to `FLASER`/`RLASER` lines, which carry none.
#[derive(Clone, Debug, Default)]
struct LaserParams {
    offset: Pose2,
    fov: Option<f64>,
    resolution: Option<f64>,
    range_max: Option<f64>,
}

/// Reads records from a CARMEN log one line at a time.
pub struct CarmenReader<R: BufRead> {
    input: R,
    file: String,
    line: usize,
    buffer: Vec<u8>,
    skip_bad_lines: bool,
    skipped: usize,
    first_skipped: Option<CarmenError>,
    ignored: usize,
    front: LaserParams,
    rear: LaserParams,
    failed: bool,
}

/// The fields of one line, with where they are for errors.
struct Fields<'a> {
    tokens: Vec<&'a str>,
    next: usize,
    kind: &'a str,
    file: &'a str,
    line: usize,
}

impl<'a> Fields<'a> {
    fn error(&self, field: &str, message: impl Into<String>) -> CarmenError {
        CarmenError {
            file: self.file.to_string(),
            line: self.line,
            field: format!("{} {field}", self.kind),
            message: message.into(),
        }
    }

    fn text(&mut self, field: &str) -> Result<&'a str, CarmenError> {
        let token = self
            .tokens
            .get(self.next)
            .copied()
            .ok_or_else(|| self.error(field, "missing: the line ends early"))?;
        self.next += 1;
        Ok(token)
    }

    fn number(&mut self, field: &str) -> Result<f64, CarmenError> {
        let token = self.text(field)?;
        token
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| self.error(field, format!("`{token}` is not a finite number")))
    }

    fn count(&mut self, field: &str, limit: usize) -> Result<usize, CarmenError> {
        let token = self.text(field)?;
        let n: usize = token
            .parse()
            .map_err(|_| self.error(field, format!("`{token}` is not a count")))?;
        if n > limit {
            return Err(self.error(field, format!("{n} is more than the {limit} allowed")));
        }
        Ok(n)
    }

    fn pose(&mut self, prefix: &str) -> Result<Pose2, CarmenError> {
        Ok(Pose2::new(
            self.number(&format!("{prefix}x"))?,
            self.number(&format!("{prefix}y"))?,
            self.number(&format!("{prefix}theta"))?,
        ))
    }

    fn ranges(&mut self, n: usize) -> Result<Vec<f32>, CarmenError> {
        (0..n)
            .map(|i| {
                let r = self.number(&format!("range {i}"))?;
                if r < 0.0 {
                    Err(self.error(&format!("range {i}"), format!("negative range {r}")))
                } else {
                    Ok(r as f32)
                }
            })
            .collect()
    }

    /// The trailing `ipc_timestamp ipc_hostname logger_timestamp`.
    fn stamps(&mut self) -> Result<(f64, String), CarmenError> {
        let stamp = self.text("ipc_timestamp")?;
        let time = stamp
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| {
                self.error("ipc_timestamp", format!("`{stamp}` is not a finite number"))
            })?;
        self.text("ipc_hostname")?;
        self.number("logger_timestamp")?;
        self.end()?;
        Ok((time, stamp.to_string()))
    }

    fn end(&self) -> Result<(), CarmenError> {
        if self.next < self.tokens.len() {
            return Err(self.error(
                "end of line",
                format!("{} unexpected fields", self.tokens.len() - self.next),
            ));
        }
        Ok(())
    }
}

/// Most beams a line may claim: guards against allocating for a corrupt count.
const MAX_BEAMS: usize = 100_000;

/// Angles of a scan of `n` beams over `fov`: an odd count spans the field of view inclusively
/// (181 beams: −90° … +90°), an even one half-open (180 beams: −90° … +89°), as lasers report.
fn beam_geometry(n: usize, fov: f64, resolution: Option<f64>) -> (f64, f64) {
    let increment = resolution.unwrap_or(if n % 2 == 1 && n > 1 {
        fov / (n - 1) as f64
    } else {
        fov / n.max(1) as f64
    });
    (-fov / 2.0, increment)
}

/// `range_max` when the log does not say: SICK scanners report no return as 81.9 m.
const DEFAULT_RANGE_MAX: f64 = 81.0;

impl<R: BufRead> CarmenReader<R> {
    /// A reader of `input`; `file` names it in errors.
    pub fn new(input: R, file: &str) -> Self {
        Self {
            input,
            file: file.to_string(),
            line: 0,
            buffer: Vec::new(),
            skip_bad_lines: false,
            skipped: 0,
            first_skipped: None,
            ignored: 0,
            front: LaserParams::default(),
            rear: LaserParams::default(),
            failed: false,
        }
    }

    /// Go on past malformed lines instead of stopping, counting them.
    pub fn skip_bad_lines(mut self, skip: bool) -> Self {
        self.skip_bad_lines = skip;
        self
    }

    /// Malformed lines passed over so far.
    pub fn skipped(&self) -> usize {
        self.skipped
    }

    /// The first malformed line passed over, if any.
    pub fn first_skipped(&self) -> Option<&CarmenError> {
        self.first_skipped.as_ref()
    }

    /// Lines of message kinds this reader does not use (e.g. `NMEA-GGA`), passed over.
    pub fn ignored(&self) -> usize {
        self.ignored
    }

    fn apply_param(&mut self, name: &str, value: &str) {
        let number = value.parse::<f64>().ok().filter(|v| v.is_finite());
        let Some(v) = number else { return };
        let (params, key) = if let Some(k) = name.strip_prefix("robot_frontlaser_") {
            (&mut self.front, k)
        } else if let Some(k) = name.strip_prefix("robot_rearlaser_") {
            (&mut self.rear, k)
        } else if let Some(k) = name.strip_prefix("laser_front_laser_") {
            (&mut self.front, k)
        } else if let Some(k) = name.strip_prefix("laser_rear_laser_") {
            (&mut self.rear, k)
        } else if name == "robot_front_laser_max" {
            (&mut self.front, "max")
        } else if name == "robot_rear_laser_max" {
            (&mut self.rear, "max")
        } else {
            return;
        };
        match key {
            "offset" => params.offset.x = v,
            "side_offset" => params.offset.y = v,
            "angular_offset" => params.offset.theta = v,
            // CARMEN keeps these two in degrees.
            "fov" => params.fov = Some(v.to_radians()),
            "resolution" => params.resolution = Some(v.to_radians()),
            "max" => params.range_max = Some(v),
            _ => {}
        }
    }

    fn parse(&mut self, text: &str) -> Result<Option<CarmenRecord>, CarmenError> {
        let tokens: Vec<&str> = text.split_whitespace().collect();
        let Some(&kind) = tokens.first() else {
            return Ok(None);
        };
        if kind.starts_with('#') {
            return Ok(None);
        }
        let mut f = Fields {
            tokens,
            next: 1,
            kind,
            file: &self.file,
            line: self.line,
        };
        match kind {
            "PARAM" => {
                let name = f.text("name")?.to_string();
                let value = f.text("value")?.to_string();
                let record = CarmenRecord::Param(name.clone(), value.clone());
                self.apply_param(&name, &value);
                Ok(Some(record))
            }
            "SYNC" => Ok(Some(CarmenRecord::Sync(f.text("tagname")?.to_string()))),
            "ODOM" => {
                let pose = f.pose("")?;
                let tv = f.number("tv")?;
                let rv = f.number("rv")?;
                f.number("accel")?;
                let (time, _) = f.stamps()?;
                Ok(Some(CarmenRecord::Odometry(Odometry {
                    time,
                    pose,
                    linear_velocity: tv,
                    angular_velocity: rv,
                })))
            }
            "TRUEPOS" => {
                let pose = f.pose("true_")?;
                let odometry = f.pose("odom_")?;
                let (time, _) = f.stamps()?;
                Ok(Some(CarmenRecord::TruePose(TruePose {
                    time,
                    pose,
                    odometry,
                })))
            }
            "FLASER" | "RLASER" => {
                let front = kind == "FLASER";
                let n = f.count("num_readings", MAX_BEAMS)?;
                let ranges = f.ranges(n)?;
                let laser_pose = f.pose("")?;
                let odometry = f.pose("odom_")?;
                let (time, stamp) = f.stamps()?;
                let params = if front { &self.front } else { &self.rear };
                let fov = params.fov.unwrap_or(std::f64::consts::PI);
                let (angle_min, angle_increment) = beam_geometry(n, fov, params.resolution);
                Ok(Some(CarmenRecord::Laser(Box::new(LaserRecord {
                    kind: if front {
                        LaserKind::Front
                    } else {
                        LaserKind::Rear
                    },
                    scan: LaserScan {
                        time,
                        angle_min,
                        angle_increment,
                        range_min: 0.0,
                        range_max: params.range_max.unwrap_or(DEFAULT_RANGE_MAX),
                        time_increment: 0.0,
                        ranges,
                    },
                    stamp,
                    laser_pose,
                    odometry,
                    mount: params.offset,
                }))))
            }
            "ROBOTLASER1" => {
                f.text("laser_type")?;
                let start_angle = f.number("start_angle")?;
                let fov = f.number("field_of_view")?;
                let resolution = f.number("angular_resolution")?;
                let range_max = f.number("maximum_range")?;
                f.number("accuracy")?;
                f.text("remission_mode")?;
                let n = f.count("num_readings", MAX_BEAMS)?;
                let ranges = f.ranges(n)?;
                let remissions = f.count("num_remissions", MAX_BEAMS)?;
                for i in 0..remissions {
                    f.number(&format!("remission {i}"))?;
                }
                let laser_pose = f.pose("laser_pose_")?;
                let odometry = f.pose("robot_pose_")?;
                for field in [
                    "tv",
                    "rv",
                    "forward_safety_dist",
                    "side_safety_dist",
                    "turn_axis",
                ] {
                    f.number(field)?;
                }
                let (time, stamp) = f.stamps()?;
                if !(fov > 0.0 && resolution > 0.0 && range_max > 0.0) {
                    return Err(f.error(
                        "field_of_view",
                        "field of view, resolution and range must be positive",
                    ));
                }
                // The mount is the laser's pose expressed in the robot's frame.
                let mount = odometry.inverse().compose(&laser_pose);
                Ok(Some(CarmenRecord::Laser(Box::new(LaserRecord {
                    kind: LaserKind::Robot,
                    scan: LaserScan {
                        time,
                        angle_min: start_angle,
                        angle_increment: resolution,
                        range_min: 0.0,
                        range_max,
                        time_increment: 0.0,
                        ranges,
                    },
                    stamp,
                    laser_pose,
                    odometry,
                    mount,
                }))))
            }
            _ => {
                self.ignored += 1;
                Ok(None)
            }
        }
    }
}

impl<R: BufRead> Iterator for CarmenReader<R> {
    type Item = Result<CarmenRecord, CarmenError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.failed {
            return None;
        }
        loop {
            self.buffer.clear();
            self.line += 1;
            match self.input.read_until(b'\n', &mut self.buffer) {
                Ok(0) => return None,
                Ok(_) => {}
                Err(e) => {
                    self.failed = true;
                    return Some(Err(CarmenError {
                        file: self.file.clone(),
                        line: self.line,
                        field: String::new(),
                        message: format!("cannot read: {e}"),
                    }));
                }
            }
            let bytes = std::mem::take(&mut self.buffer);
            let parsed = match std::str::from_utf8(&bytes) {
                Ok(text) => self.parse(text),
                Err(_) => Err(CarmenError {
                    file: self.file.clone(),
                    line: self.line,
                    field: String::new(),
                    message: "not text (invalid UTF-8)".to_string(),
                }),
            };
            self.buffer = bytes;
            match parsed {
                Ok(Some(record)) => return Some(Ok(record)),
                Ok(None) => continue,
                Err(e) if self.skip_bad_lines => {
                    self.skipped += 1;
                    self.first_skipped.get_or_insert(e);
                }
                Err(e) => {
                    self.failed = true;
                    return Some(Err(e));
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn read(text: &str) -> Vec<Result<CarmenRecord, CarmenError>> {
        CarmenReader::new(text.as_bytes(), "t.clf").collect()
    }

    fn flaser(n: usize) -> String {
        let ranges: Vec<String> = (0..n)
            .map(|i| format!("{:.2}", 1.0 + i as f64 * 0.01))
            .collect();
        format!(
            "FLASER {n} {} 1.0 2.0 0.5 1.1 2.1 0.6 976052905.167303 nohost 0.25\n",
            ranges.join(" ")
        )
    }

    #[test]
    fn reads_every_line_kind() {
        let text = format!(
            "# comment\nPARAM robot_frontlaser_offset 0.1 nohost 0\nSYNC start\nODOM 1 2 0.3 0.5 0.1 0 12.5 nohost 0.1\n{}TRUEPOS 1 2 3 4 5 6 7.5 nohost 0\nNMEA-GGA 1 2 3\n",
            flaser(180)
        );
        let records: Vec<CarmenRecord> = read(&text).into_iter().map(Result::unwrap).collect();
        assert_eq!(records.len(), 5);
        assert!(
            matches!(&records[0], CarmenRecord::Param(n, v) if n == "robot_frontlaser_offset" && v == "0.1")
        );
        assert!(matches!(&records[1], CarmenRecord::Sync(t) if t == "start"));
        let CarmenRecord::Odometry(o) = &records[2] else {
            panic!()
        };
        assert_eq!((o.time, o.pose.theta, o.linear_velocity), (12.5, 0.3, 0.5));
        let CarmenRecord::Laser(l) = &records[3] else {
            panic!()
        };
        assert_eq!(l.scan.ranges.len(), 180);
        assert_eq!(l.stamp, "976052905.167303");
        assert_eq!(l.mount.x, 0.1);
        assert_eq!((l.laser_pose.x, l.odometry.theta), (1.0, 0.6));
        // 180 beams over the default 180°: −90° … +89° in 1° steps.
        assert!((l.scan.angle_min + std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert!((l.scan.angle_increment - 1f64.to_radians()).abs() < 1e-12);
        let CarmenRecord::TruePose(t) = &records[4] else {
            panic!()
        };
        assert_eq!((t.pose.x, t.odometry.theta, t.time), (1.0, 6.0, 7.5));
    }

    #[test]
    fn beam_counts_and_fields_of_view() {
        for (n, fov_deg, first, step) in [
            (181, None, -90.0, 1.0),
            (360, None, -90.0, 0.5),
            (361, None, -90.0, 0.5),
            (1081, Some(270.0), -135.0, 0.25),
        ] {
            let param = fov_deg.map_or(String::new(), |f: f64| {
                format!("PARAM laser_front_laser_fov {f}\n")
            });
            let records = read(&format!("{param}{}", flaser(n)));
            let scan = records
                .into_iter()
                .filter_map(|r| match r.unwrap() {
                    CarmenRecord::Laser(l) => Some(l.scan),
                    _ => None,
                })
                .next()
                .unwrap();
            assert_eq!(scan.ranges.len(), n);
            assert!((scan.angle_min.to_degrees() - first).abs() < 1e-9, "{n}");
            assert!(
                (scan.angle_increment.to_degrees() - step).abs() < 1e-9,
                "{n}"
            );
        }
    }

    #[test]
    fn robotlaser1_carries_its_own_geometry() {
        let ranges = ["2.0"; 5].join(" ");
        let line = format!(
            "ROBOTLASER1 0 -0.5 1.0 0.25 8.0 0.01 0 5 {ranges} 2 0.5 0.5 1.2 0.0 0.0 1.0 0.0 0.0 0.3 0.0 0.5 0.2 0.0 123.5 host 0.2\n"
        );
        let records = read(&line);
        let CarmenRecord::Laser(l) = records[0].as_ref().unwrap() else {
            panic!()
        };
        assert_eq!(l.kind, LaserKind::Robot);
        assert_eq!(
            (l.scan.angle_min, l.scan.angle_increment, l.scan.range_max),
            (-0.5, 0.25, 8.0)
        );
        assert!(
            (l.mount.x - 0.2).abs() < 1e-12 && l.mount.y.abs() < 1e-12,
            "{:?}",
            l.mount
        );
        assert_eq!(l.scan.time, 123.5);
    }

    #[test]
    fn timestamps_going_backwards_keep_file_order() {
        let text = "ODOM 0 0 0 0 0 0 5.0 h 0\nODOM 0 0 0 0 0 0 4.0 h 0\n";
        let times: Vec<f64> = read(text)
            .into_iter()
            .map(|r| match r.unwrap() {
                CarmenRecord::Odometry(o) => o.time,
                _ => unreachable!(),
            })
            .collect();
        assert_eq!(times, vec![5.0, 4.0]);
    }

    fn error_of(text: &str) -> CarmenError {
        read(text)
            .into_iter()
            .find_map(Result::err)
            .expect("an error")
    }

    #[test]
    fn every_kind_of_malformed_line_names_line_and_field() {
        let good = flaser(3);
        let cases: Vec<(String, &str, &str)> = vec![
            (
                good.replace(" 1.01 ", " x1 "),
                "FLASER range 1",
                "not a finite number",
            ),
            (
                good.replace("FLASER 3", "FLASER 4"),
                "FLASER ipc_timestamp",
                "not a finite number",
            ),
            (
                good.replace(" nohost 0.25", ""),
                "FLASER ipc_hostname",
                "line ends early",
            ),
            (
                good.replace(" 0.25\n", " 0.25 7\n"),
                "FLASER end of line",
                "unexpected fields",
            ),
            (
                good.replace("FLASER 3", "FLASER 9999999"),
                "FLASER num_readings",
                "more than",
            ),
            (
                good.replace("FLASER 3", "FLASER -3"),
                "FLASER num_readings",
                "not a count",
            ),
            (
                good.replace(" 1.01 ", " -1.0 "),
                "FLASER range 1",
                "negative range",
            ),
            (
                good.replace("976052905.167303", "nan"),
                "FLASER ipc_timestamp",
                "not a finite",
            ),
            ("ODOM 1 2\n".to_string(), "ODOM theta", "line ends early"),
            (
                "ODOM 1 2 3 4 5 6 7 h z\n".to_string(),
                "ODOM logger_timestamp",
                "not a finite",
            ),
            (
                "TRUEPOS 1 2 3 4 5\n".to_string(),
                "TRUEPOS odom_theta",
                "line ends early",
            ),
            (
                "PARAM lonely\n".to_string(),
                "PARAM value",
                "line ends early",
            ),
            (
                "ROBOTLASER1 0 0 0 0.1 8 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 1 h 0\n".to_string(),
                "ROBOTLASER1 field_of_view",
                "must be positive",
            ),
        ];
        for (text, field, words) in cases {
            let text = format!("# header\n{text}");
            let err = error_of(&text);
            assert_eq!(err.line, 2, "{err}");
            assert_eq!(err.field, field, "{err}");
            assert!(err.to_string().contains(words), "{err}");
            assert!(err.to_string().starts_with("t.clf:2: field `"), "{err}");
        }
        let mut bytes = b"ODOM 1 2 3 4 5 6 7 h 0\n".to_vec();
        bytes.extend_from_slice(b"ODOM \xff\xfe\n");
        let err: Vec<_> = CarmenReader::new(&bytes[..], "t.clf").collect();
        let err = err[1].as_ref().unwrap_err();
        assert_eq!(err.line, 2);
        assert!(err.message.contains("UTF-8"));
    }

    #[test]
    fn skip_bad_lines_goes_on_and_counts() {
        let text = format!("{}ODOM 1 2\n{}FLASER x\n", flaser(3), flaser(3));
        let mut reader = CarmenReader::new(text.as_bytes(), "t.clf").skip_bad_lines(true);
        let good = reader.by_ref().filter(|r| r.is_ok()).count();
        assert_eq!(good, 2);
        assert_eq!(reader.skipped(), 2);
        assert_eq!(reader.first_skipped().unwrap().line, 2);
        // Without it, reading stops at the first bad line.
        let strict: Vec<_> = CarmenReader::new(text.as_bytes(), "t.clf").collect();
        assert_eq!(strict.len(), 2);
        assert!(strict[1].is_err());
    }
}
