//! Ctrl-C, or the TERM a service manager or a shell's `kill` sends, as a request to stop: the
//! loop ends its run, the robot is stopped and a recording is finished and closed (an interrupt
//! must never cost what was recorded). A second signal ends the process at once.

use std::future::poll_fn;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::task::Poll;
use tokio::signal::unix::{Signal, SignalKind, signal};

/// A flag that turns true at the first Ctrl-C or TERM.
pub fn stop_on_interrupt() -> anyhow::Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    let flag = Arc::clone(&stop);
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    // Registered here, before the run starts, so that no early signal kills the process.
    let (mut interrupt, mut terminate) = runtime.block_on(async {
        Ok::<_, std::io::Error>((
            signal(SignalKind::interrupt())?,
            signal(SignalKind::terminate())?,
        ))
    })?;
    std::thread::Builder::new()
        .name("interrupt".into())
        .spawn(move || {
            runtime.block_on(async {
                let (first, _) = either(&mut interrupt, &mut terminate).await;
                eprintln!("{first}: stopping and closing files (Ctrl-C again to quit now)");
                flag.store(true, Ordering::Relaxed);
                let (_, code) = either(&mut interrupt, &mut terminate).await;
                std::process::exit(code);
            })
        })?;
    Ok(stop)
}

/// The next of the two signals to come: its name, and the exit status a process ended by it
/// has (128 + its number).
async fn either(interrupt: &mut Signal, terminate: &mut Signal) -> (&'static str, i32) {
    poll_fn(|cx| {
        if interrupt.poll_recv(cx).is_ready() {
            Poll::Ready(("Ctrl-C", 130))
        } else if terminate.poll_recv(cx).is_ready() {
            Poll::Ready(("TERM", 143))
        } else {
            Poll::Pending
        }
    })
    .await
}
