//! What this process takes of the machine, as Linux tells it (`/proc/self`): for the figures a
//! long run prints, never for decisions. Elsewhere each is `None`.

/// Resident set size now (bytes).
pub fn resident_memory() -> Option<u64> {
    status_kilobytes("VmRSS:").map(|kb| kb * 1024)
}

/// Peak resident set size (bytes).
pub fn peak_memory() -> Option<u64> {
    status_kilobytes("VmHWM:").map(|kb| kb * 1024)
}

/// What the C allocator holds from the system, and how much of that the program is using
/// (bytes): glibc's `mallinfo2`. Resident memory that grows while the part in use stays flat is
/// the allocator's free room (fragmentation), not a leak.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Heap {
    /// Bytes the allocator has from the system: its arenas and its own mappings.
    pub held: u64,
    /// Bytes of those in blocks the program has not freed.
    pub in_use: u64,
}

/// The allocator's figures now, where it is glibc's.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
pub fn heap() -> Option<Heap> {
    // SAFETY: mallinfo2 takes no arguments and returns a plain struct by value; glibc has had
    // it since 2.33, which every distribution this builds on ships.
    let info = unsafe { libc::mallinfo2() };
    let mapped = info.hblkhd as u64;
    Some(Heap {
        held: info.arena as u64 + mapped,
        in_use: info.uordblks as u64 + mapped,
    })
}

/// The allocator's figures now, where it is glibc's.
#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
pub fn heap() -> Option<Heap> {
    None
}

fn status_kilobytes(field: &str) -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with(field))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// CPU time used by all of its threads, user and system (s).
pub fn cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the command name, which is in parentheses and may hold spaces.
    let fields: Vec<&str> = stat.rsplit_once(')')?.1.split_whitespace().collect();
    let user: f64 = fields.get(11)?.parse().ok()?;
    let system: f64 = fields.get(12)?.parse().ok()?;
    // Clock ticks: 100 a second on every Linux this runs on (USER_HZ).
    Some((user + system) / 100.0)
}

#[cfg(test)]
mod tests {
    #[test]
    fn this_process_has_memory_and_time() {
        if !std::path::Path::new("/proc/self/status").exists() {
            panic!("no /proc here: these figures are Linux's");
        }
        let rss = super::resident_memory().expect("VmRSS");
        let peak = super::peak_memory().expect("VmHWM");
        assert!(rss > 0 && peak >= rss, "rss {rss}, peak {peak}");
        // A block held is counted in use until it is freed, and then no longer. Other tests
        // allocate at the same time, hence the 64 MB of slack on a 256 MB block.
        let before = super::heap().expect("glibc's mallinfo2");
        let block = std::hint::black_box(vec![1u8; 256 << 20]);
        let holding = super::heap().expect("mallinfo2");
        assert!(
            holding.in_use >= before.in_use + (192 << 20) && holding.held >= holding.in_use,
            "before {before:?}, holding 256 MB {holding:?}"
        );
        drop(block);
        let after = super::heap().expect("mallinfo2");
        assert!(
            after.in_use + (192 << 20) <= holding.in_use,
            "freed 256 MB: {after:?}"
        );
        // Work until the kernel has counted more of it (a tick is 10 ms), however loaded the
        // machine: the count grows with the work and never falls.
        let before = super::cpu_seconds().expect("stat");
        assert!(before >= 0.0);
        let spin = std::time::Instant::now();
        let mut x = 0u64;
        while super::cpu_seconds().expect("stat") <= before {
            assert!(
                spin.elapsed().as_secs() < 30,
                "no CPU time counted in 30 s of work"
            );
            for _ in 0..100_000 {
                x = x.wrapping_add(std::hint::black_box(1));
            }
        }
        std::hint::black_box(x);
    }
}
