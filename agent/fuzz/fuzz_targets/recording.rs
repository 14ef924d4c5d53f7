//! Any bytes as a recording (MCAP, as `agent serve --record` writes it): read record by record
//! as replay does. Errors and recovered damage are fine, panics, hangs and runaway allocations
//! are bugs.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let path = scratch_file(data);
    let _ = agent::record::for_each(&path, |_, _| {});
});

/// The bytes as a file (the reader takes a path, as the robot's recordings are files), in memory
/// where the system has a memory file system.
fn scratch_file(data: &[u8]) -> std::path::PathBuf {
    let dir = if std::path::Path::new("/dev/shm").is_dir() {
        std::path::PathBuf::from("/dev/shm")
    } else {
        std::env::temp_dir()
    };
    let path = dir.join(format!("agent-fuzz-recording-{}.mcap", std::process::id()));
    std::fs::write(&path, data).expect("a scratch file for the fuzz input");
    path
}
