//! Any text as a world file: errors are fine, panics, hangs and runaway allocations are bugs.
#![no_main]

use agent::sense::sim::robot::RobotConfig;
use agent::sense::sim::world::load_world_from_str;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        // No folder: a world naming a map file finds none, as it should.
        let nowhere = std::path::Path::new("/nonexistent-fuzz-folder");
        let _ = load_world_from_str(text, "fuzz.toml", Some(nowhere), &RobotConfig::default());
    }
});
