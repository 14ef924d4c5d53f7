//! Ctrl-C as a request to stop: the loop ends its run, the robot is stopped and a recording is
//! finished and closed (an interrupt must never cost what was recorded). A second Ctrl-C ends
//! the process at once.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// A flag that turns true at the first Ctrl-C.
pub fn stop_on_interrupt() -> anyhow::Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    let flag = Arc::clone(&stop);
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    // Registered here, before the run starts, so that no early Ctrl-C kills the process.
    let mut signals = runtime.block_on(async {
        tokio::signal::unix::signal(tokio::signal::unix::SignalKind::interrupt())
    })?;
    std::thread::Builder::new()
        .name("interrupt".into())
        .spawn(move || {
            runtime.block_on(async {
                signals.recv().await;
                eprintln!("interrupted: stopping and closing files (Ctrl-C again to quit now)");
                flag.store(true, Ordering::Relaxed);
                signals.recv().await;
                std::process::exit(130);
            })
        })?;
    Ok(stop)
}
