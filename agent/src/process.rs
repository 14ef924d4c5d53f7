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
