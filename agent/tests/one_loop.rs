//! One robot loop: a short exploration run in lockstep on the simulator, recorded, then the same
//! loop on its recording, which must decide exactly what it decided; a changed setting, a
//! tampered recording and a recording cut short must each show.

use agent::commands::explore::{self, ExplorationOptions, ExplorationSettings, PoseSource};
use agent::commands::replay::{ReplayReport, replay};
use agent::explore::explorer::Strategy;
use agent::record::{self, Record, Recorder};
use agent::robot_loop::LoopSettings;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// A 25 s run in the maze with the robot's own SLAM, recorded once for all the tests here.
fn recorded_run() -> &'static (tempfile::TempDir, PathBuf, explore::ExplorationReport) {
    static RUN: OnceLock<(tempfile::TempDir, PathBuf, explore::ExplorationReport)> =
        OnceLock::new();
    RUN.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("explore.mcap");
        let run = explore::run(&ExplorationOptions {
            world: "maze".into(),
            strategy: Strategy::Left,
            seed: 3,
            max_time: 25.0,
            pose: PoseSource::Slam,
            sim_config: None,
            settings: ExplorationSettings::default(),
            record: Some(path.clone()),
        })
        .expect("the maze runs");
        (dir, path, run.report)
    })
}

fn replayed(path: &Path, settings: &LoopSettings) -> ReplayReport {
    let report = replay(path, settings).expect("the recording replays");
    println!("{report}");
    report
}

#[test]
fn the_loop_on_its_recording_decides_what_it_decided_in_lockstep() {
    let (_, path, run) = recorded_run();
    assert!(run.path_length_m > 1.0, "the robot hardly moved: {run:?}");
    let report = replayed(path, &LoopSettings::default());
    assert!(report.identical(), "{report}");
    // Every kind of decision was made and compared, not just a few.
    for (kind, least) in [
        ("tracker poses", 900),
        ("motor commands", 20),
        ("SLAM poses", 20),
        ("maps sent", 20),
        ("perception", 40),
        ("arm aims", 100),
    ] {
        let c = report.of(kind);
        assert!(c.recorded >= least, "{kind}: {c}");
    }
}

#[test]
fn a_changed_setting_shows_in_the_replay() {
    let (_, path, _) = recorded_run();
    let mut settings = LoopSettings::default();
    // The explorer drives a little slower.
    settings.explorer.drive.max_linear *= 0.9;
    let report = replayed(path, &settings);
    assert!(!report.identical(), "{report}");
    assert!(
        report.of("motor commands").first_difference.is_some(),
        "{report}"
    );
}

#[test]
fn a_tampered_recording_shows_in_the_replay() {
    let (dir, path, _) = recorded_run();
    let records = record::read(path).unwrap();
    assert!(records.damage.is_none());
    let tampered = dir.path().join("tampered.mcap");
    let recorder = Recorder::create(&tampered).unwrap();
    let mut scans = 0;
    let mut changed_at = None;
    for (time, mut r) in records.records {
        if let Record::Laser { scan, .. } = &mut r {
            scans += 1;
            // One scan, ten seconds in: a wall seen 30 cm nearer across a quarter of it.
            if scans == 400 {
                for range in scan.ranges.iter_mut().take(270) {
                    *range -= 0.3;
                }
                changed_at = Some(time);
            }
        }
        recorder.record(time, &r);
    }
    recorder.finish().unwrap();
    let changed_at = changed_at.expect("the run had 400 scans");
    let report = replayed(&tampered, &LoopSettings::default());
    assert!(!report.identical(), "{report}");
    let poses = report.of("tracker poses");
    assert_eq!(poses.recorded, poses.replayed);
    // Nothing differs before the tampered scan.
    let first = poses.first_difference.expect("a pose differs");
    assert!(first >= changed_at - 1e-6, "{first} before {changed_at}");
}

#[test]
fn a_recording_cut_short_replays_up_to_the_cut() {
    let (dir, path, _) = recorded_run();
    let bytes = std::fs::read(path).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 3 / 5]).unwrap();
    let whole = replayed(path, &LoopSettings::default());
    let report = replayed(&cut, &LoopSettings::default());
    assert!(
        report.recording.contains("cut short"),
        "{}",
        report.recording
    );
    // What was kept replays exactly, every output of it: none is left out at the cut.
    assert!(report.identical(), "{report}");
    let (kept, all) = (
        report.of("tracker poses").recorded,
        whole.of("tracker poses").recorded,
    );
    assert!(kept > all / 4 && kept < all, "{kept} of {all}");
}
