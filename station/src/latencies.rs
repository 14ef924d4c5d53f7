//! Latencies over a whole run in bounded memory: a histogram of logarithmic bins (1 % wide) for
//! the run's quantiles, and the latest few for what the top bar shows now. A station attached
//! for hours takes 40 poses a second; keeping each (as it once did) grew by 1 MB an hour.

use std::collections::VecDeque;

/// The least latency told apart (ms); below it (and negative ones, from clocks set apart) counts
/// as this.
const LEAST_MS: f64 = 0.01;
/// Each bin is this much wider than the one before: quantiles are within 1 %.
const GROWTH: f64 = 1.01;
/// Bins from [`LEAST_MS`] to about 100 s; longer counts as the last.
const BINS: usize = 1621;
/// Latest latencies kept for the "now" figure.
const RECENT: usize = 40;

/// A run's latencies (ms).
#[derive(Clone, Debug)]
pub struct Latencies {
    counts: Vec<u64>,
    total: u64,
    recent: VecDeque<f64>,
}

impl Default for Latencies {
    fn default() -> Self {
        Self {
            counts: vec![0; BINS],
            total: 0,
            recent: VecDeque::with_capacity(RECENT),
        }
    }
}

impl Latencies {
    /// Takes one latency (ms).
    pub fn push(&mut self, ms: f64) {
        let bin = if ms.is_nan() || ms <= LEAST_MS {
            0
        } else {
            ((ms / LEAST_MS).ln() / GROWTH.ln()).ceil() as usize
        };
        self.counts[bin.min(BINS - 1)] += 1;
        self.total += 1;
        if self.recent.len() == RECENT {
            self.recent.pop_front();
        }
        self.recent.push_back(ms);
    }

    /// How many were taken.
    pub fn count(&self) -> u64 {
        self.total
    }

    /// Forgets every one taken.
    pub fn clear(&mut self) {
        if self.total > 0 {
            self.counts.fill(0);
            self.total = 0;
            self.recent.clear();
        }
    }

    /// The `p`-quantile (0 to 1) of the whole run by the nearest rank, as its bin's upper edge
    /// (at most 1 % above the true value); `None` before any.
    pub fn quantile(&self, p: f64) -> Option<f64> {
        if self.total == 0 {
            return None;
        }
        let rank = ((p * self.total as f64).ceil() as u64).clamp(1, self.total);
        let mut seen = 0;
        for (bin, &n) in self.counts.iter().enumerate() {
            seen += n;
            if seen >= rank {
                return Some(LEAST_MS * GROWTH.powi(bin as i32));
            }
        }
        None
    }

    /// The median of the latest few, exactly (what the link does now).
    pub fn recent_median(&self) -> Option<f64> {
        let recent: Vec<f64> = self.recent.iter().copied().collect();
        crate::state::quantile(&recent, 0.5)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_are_within_a_percent_of_the_exact_ones() {
        let values: Vec<f64> = (1..=10_000).map(|i| f64::from(i) * 0.037).collect();
        let mut l = Latencies::default();
        for v in &values {
            l.push(*v);
        }
        for p in [0.01, 0.5, 0.9, 0.99, 1.0] {
            let exact = crate::state::quantile(&values, p).unwrap();
            let binned = l.quantile(p).unwrap();
            assert!(
                binned >= exact * (1.0 - 1e-9) && binned <= exact * 1.0101,
                "p {p}: {binned} against {exact}"
            );
        }
        assert_eq!(l.count(), 10_000);
    }

    #[test]
    fn the_recent_median_follows_the_latest_and_extremes_stay_in_range() {
        let mut l = Latencies::default();
        for _ in 0..100 {
            l.push(500.0);
        }
        for _ in 0..RECENT {
            l.push(20.0);
        }
        assert_eq!(l.recent_median(), Some(20.0));
        l.push(-3.0);
        l.push(1e9);
        l.push(f64::NAN);
        assert_eq!(l.quantile(0.0), Some(LEAST_MS));
        assert!(l.quantile(1.0).unwrap() > 90_000.0);
        l.clear();
        assert_eq!(l.quantile(0.5), None);
        assert_eq!(l.recent_median(), None);
    }
}
