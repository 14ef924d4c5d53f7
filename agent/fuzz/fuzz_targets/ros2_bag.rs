//! Any bytes as a ROS 2 bag (MCAP with CDR messages), a laser and an odometry topic read as
//! `agent slam --bag` reads them. Errors are fine, panics, hangs and runaway allocations are
//! bugs.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let dir = if std::path::Path::new("/dev/shm").is_dir() {
        std::path::PathBuf::from("/dev/shm")
    } else {
        std::env::temp_dir()
    };
    let path = dir.join(format!("agent-fuzz-bag-{}.mcap", std::process::id()));
    std::fs::write(&path, data).expect("a scratch file for the fuzz input");
    let _ = agent::sense::ros2::bag::read_bag(&path, "/scan", Some("/odom"));
});
