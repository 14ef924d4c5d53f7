//! IMU logs as the simulator writes them (`imu.txt`: `timestamp roll pitch yaw_rate`, `#`
//! comments), read as a stream and asked for the attitude at each scan's time.

use crate::sense::Imu;
use anyhow::{Context, Result, bail};
use std::fs::File;
use std::io::{BufRead, BufReader, Lines};
use std::path::{Path, PathBuf};

/// Reads an IMU log forward and interpolates roll and pitch at requested times.
pub struct ImuLog {
    path: PathBuf,
    lines: Lines<BufReader<File>>,
    line: usize,
    before: Option<Imu>,
    after: Option<Imu>,
    ended: bool,
}

impl ImuLog {
    /// Opens `path`.
    pub fn open(path: &Path) -> Result<Self> {
        let file =
            File::open(path).with_context(|| format!("cannot open IMU log {}", path.display()))?;
        Ok(Self {
            path: path.to_path_buf(),
            lines: BufReader::new(file).lines(),
            line: 0,
            before: None,
            after: None,
            ended: false,
        })
    }

    /// The next sample, or None at the end.
    fn next_sample(&mut self) -> Result<Option<Imu>> {
        for line in self.lines.by_ref() {
            self.line += 1;
            let line = line.with_context(|| format!("{}:{}", self.path.display(), self.line))?;
            let text = line.trim();
            if text.is_empty() || text.starts_with('#') {
                continue;
            }
            let fields: Vec<&str> = text.split_whitespace().collect();
            let names = ["timestamp", "roll", "pitch", "yaw_rate"];
            if fields.len() != names.len() {
                bail!(
                    "{}:{}: expected 4 fields ({}), found {}",
                    self.path.display(),
                    self.line,
                    names.join(" "),
                    fields.len()
                );
            }
            let mut values = [0.0; 4];
            for (k, (field, name)) in fields.iter().zip(names).enumerate() {
                values[k] = field
                    .parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite())
                    .with_context(|| {
                        format!(
                            "{}:{}: field {name}: not a finite number: {field:?}",
                            self.path.display(),
                            self.line
                        )
                    })?;
            }
            return Ok(Some(Imu {
                time: values[0],
                roll: values[1],
                pitch: values[2],
                yaw_rate: values[3],
            }));
        }
        Ok(None)
    }

    /// Roll and pitch (rad) at `time`, interpolated between the samples around it; None
    /// before the first sample and after the last. Times are asked in increasing order; one
    /// that goes back (logs' timestamps do) gets the earlier of the two samples held.
    pub fn attitude_at(&mut self, time: f64) -> Result<Option<(f64, f64)>> {
        while !self.ended && self.after.is_none_or(|a| a.time < time) {
            match self.next_sample()? {
                Some(sample) => {
                    if let Some(a) = self.after.take() {
                        self.before = Some(a);
                    }
                    self.after = Some(sample);
                }
                None => self.ended = true,
            }
        }
        Ok(match (self.before, self.after) {
            (Some(b), Some(a)) if b.time <= time && time <= a.time => {
                let span = a.time - b.time;
                let f = if span > 0.0 {
                    (time - b.time) / span
                } else {
                    0.0
                };
                Some((
                    b.roll + f * (a.roll - b.roll),
                    b.pitch + f * (a.pitch - b.pitch),
                ))
            }
            (_, Some(a)) if a.time == time => Some((a.roll, a.pitch)),
            (Some(b), Some(_)) if time < b.time => Some((b.roll, b.pitch)),
            _ => None,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn log(text: &str) -> (tempfile::TempDir, PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("imu.txt");
        std::fs::File::create(&path)
            .unwrap()
            .write_all(text.as_bytes())
            .unwrap();
        (dir, path)
    }

    #[test]
    fn attitude_is_interpolated_between_samples_and_unknown_outside_them() {
        let (_dir, path) = log("# timestamp roll pitch yaw_rate\n1.0 0.0 0.2 0\n2.0 0.1 0.0 0\n");
        let mut imu = ImuLog::open(&path).unwrap();
        assert_eq!(imu.attitude_at(0.5).unwrap(), None);
        let (roll, pitch) = imu.attitude_at(1.5).unwrap().unwrap();
        assert!((roll - 0.05).abs() < 1e-12 && (pitch - 0.1).abs() < 1e-12);
        assert_eq!(imu.attitude_at(2.0).unwrap(), Some((0.1, 0.0)));
        assert_eq!(imu.attitude_at(2.5).unwrap(), None);
    }

    #[test]
    fn a_malformed_line_names_file_line_and_field() {
        let (_dir, path) = log("1.0 0 0 0\n2.0 0 x 0\n");
        let mut imu = ImuLog::open(&path).unwrap();
        let error = imu.attitude_at(1.5).unwrap_err().to_string();
        assert!(
            error.contains("imu.txt:2") && error.contains("pitch"),
            "{error}"
        );
        let (_dir, path) = log("1.0 0 0\n");
        let error = ImuLog::open(&path)
            .unwrap()
            .attitude_at(1.0)
            .unwrap_err()
            .to_string();
        assert!(
            error.contains("imu.txt:1") && error.contains("4 fields"),
            "{error}"
        );
    }
}
