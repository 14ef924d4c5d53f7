//! `agent record --laser ...`: logs a real laser for later. The robot loop runs on it as
//! `agent serve --laser` does (so the recording replays with `agent replay` and exports with
//! `agent export`), with no station; `--carmen` also writes every scan as a CARMEN log for
//! `agent slam`.

use crate::platform::devices::DevicePlatform;
use crate::platform::{Platform, PlatformEvent};
use crate::record::{RecordSink, Recorder};
use crate::robot_loop::stations::NoStations;
use crate::robot_loop::{self, LoopSettings, RunOptions};
use crate::sense::SensorEvent;
use crate::sense::carmen::CarmenWriter;
use crate::sense::hokuyo::driver::LaserAddress;
use anyhow::{Context, Result, bail};
use std::io::BufWriter;
use std::ops::ControlFlow;
use std::path::PathBuf;

/// What `agent record` was asked.
#[derive(Clone, Debug)]
pub struct RecordOptions {
    /// The laser.
    pub laser: LaserAddress,
    /// The body's description (`robot.toml`); a laser carried by hand if none.
    pub robot: Option<PathBuf>,
    /// The loop's recording (MCAP).
    pub out: Option<PathBuf>,
    /// The scans as a CARMEN log.
    pub carmen: Option<PathBuf>,
    /// Seconds to record (`None`: until interrupted).
    pub duration: Option<f64>,
}

/// Records until the duration or Ctrl-C; both files are whole whichever ends it.
pub fn record(options: &RecordOptions) -> Result<()> {
    if options.out.is_none() && options.carmen.is_none() {
        bail!("nothing to record into: give --out run.mcap, --carmen run.clf, or both");
    }
    let mut platform = DevicePlatform::open(&options.laser, options.robot.as_deref())?;
    // Before the files are made, so that no Ctrl-C leaves them unfinished.
    let stop = super::interrupt::stop_on_interrupt()?;
    let recorder = options.out.as_deref().map(Recorder::create).transpose()?;
    let mut carmen = match &options.carmen {
        Some(path) => {
            let file = std::fs::File::create(path)
                .with_context(|| format!("creating {}", path.display()))?;
            Some(CarmenWriter::new(BufWriter::new(file), "hokuyo"))
        }
        None => None,
    };
    let mount = platform.description().laser_mount();
    let mut header_written = false;
    let mut written = 0u64;
    let mut failed: Option<std::io::Error> = None;
    eprintln!(
        "recording {} on {} (Ctrl-C to stop)",
        platform.description().name,
        options.laser
    );
    let (robot, _) = robot_loop::run_live(
        &mut platform,
        &NoStations,
        recorder.as_ref().map(|r| r as &dyn RecordSink),
        &LoopSettings::default(),
        &RunOptions {
            duration: options.duration,
            stop: Some(&*stop),
            ..RunOptions::default()
        },
        |step, event, _, _| {
            let (Some(out), PlatformEvent::Sensor(SensorEvent::Laser(scan))) =
                (carmen.as_mut(), event)
            else {
                return ControlFlow::Continue(());
            };
            let mut line = || -> std::io::Result<()> {
                if !header_written {
                    header_written = true;
                    let fov = scan.angle_increment * (scan.ranges.len().max(1) - 1) as f64;
                    out.header(
                        &format!("a Hokuyo on {}, encoder-free", options.laser),
                        mount,
                        fov,
                        scan.angle_increment,
                        scan.range_max,
                    )?;
                }
                // No odometry: the pose written is the tracker's, for a first look; `agent
                // slam` tracks the scans afresh.
                let pose = step.estimate;
                out.laser(scan, pose.compose(&mount), pose)
            };
            match line() {
                Ok(()) => {
                    written += 1;
                    ControlFlow::Continue(())
                }
                Err(e) => {
                    failed = Some(e);
                    ControlFlow::Break(())
                }
            }
        },
    );
    // Both files are finished whatever befell either; the first error is then said.
    let mcap = recorder.map(Recorder::finish).transpose();
    let clf = carmen.map(CarmenWriter::finish).transpose();
    mcap?;
    clf.context("closing the CARMEN log")?;
    if let Some(e) = failed {
        bail!("writing the CARMEN log: {e}");
    }
    let status = platform.laser_status();
    println!(
        "recorded {:.1} s: {} scans ({} into the CARMEN log), the laser lost {} times, {} damaged replies skipped",
        robot.report().seconds,
        robot.report().scans,
        written,
        status.losses,
        status.damaged
    );
    Ok(())
}
