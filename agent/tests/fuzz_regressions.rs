//! The inputs kept from fuzzing the agent's readers of outside files (`agent/fuzz/regressions/`:
//! the seeds, and every case a run found, once mended), each read again as its fuzz target reads
//! it: every one must end in a value or an error, never a panic.

use agent::sense::carmen::CarmenReader;
use agent::sense::sim::robot::RobotConfig;
use agent::sense::sim::world::load_world_from_str;
use std::path::{Path, PathBuf};

/// The kept inputs of `target`; at least one, or the folder is missing and the test says so.
fn kept(target: &str) -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fuzz/regressions")
        .join(target);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e} (the fuzz regressions must be kept)", dir.display()))
        .map(|entry| entry.unwrap().path())
        .collect();
    files.sort();
    assert!(!files.is_empty(), "{}: no kept input", dir.display());
    files
}

#[test]
fn kept_carmen_inputs_are_read_to_an_end() {
    let mut errors = 0;
    for file in kept("carmen") {
        let data = std::fs::read(&file).unwrap();
        let strict: Vec<_> = CarmenReader::new(&data[..], "kept.clf")
            .take(100_000)
            .collect();
        errors += strict.iter().filter(|r| r.is_err()).count();
        let lenient = CarmenReader::new(&data[..], "kept.clf").skip_bad_lines(true);
        assert!(
            lenient.take(100_000).all(|r| r.is_ok()),
            "{}",
            file.display()
        );
    }
    // The kept inputs are bad ones: the strict reader must have said so.
    assert!(errors > 0, "no kept CARMEN input is malformed");
}

#[test]
fn kept_world_files_load_or_are_refused_in_words() {
    let robot = RobotConfig::default();
    let mut refused = 0;
    for file in kept("world") {
        let data = std::fs::read(&file).unwrap();
        let Ok(text) = std::str::from_utf8(&data) else {
            continue;
        };
        if let Err(e) =
            load_world_from_str(text, "kept.toml", Some(Path::new("/nonexistent")), &robot)
        {
            assert!(
                e.to_string().contains("kept.toml"),
                "{}: {e}",
                file.display()
            );
            refused += 1;
        }
    }
    assert!(refused > 0, "no kept world file is refused");
}

#[test]
fn kept_recordings_and_bags_are_read_or_refused() {
    let mut refused = 0;
    for file in kept("recording") {
        if agent::record::for_each(&file, |_, _| {}).is_err() {
            refused += 1;
        }
    }
    for file in kept("ros2_bag") {
        if agent::sense::ros2::bag::read_bag(&file, "/scan", Some("/odom")).is_err() {
            refused += 1;
        }
    }
    assert!(refused > 0, "no kept recording or bag is refused");
}
