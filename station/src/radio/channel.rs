//! One direction of a radio link as a function of its settings, its seed and what is offered
//! to it: whether each datagram arrives and when. Nothing here touches a socket or a clock, so
//! the same seed and the same offers give the same fates, and the model is tested on its own.
//!
//! A datagram waits in the sender's queue behind those before it while the link sends at its
//! rate (a full queue drops it, as a radio's buffer does), is lost on the air by a
//! Gilbert–Elliott process (a good and a bad state, so losses come in bursts as behind concrete),
//! and arrives after the radio's delay and jitter, in order unless a reordering draws it out.
//! Within an outage nothing gets through.

/// A Gilbert–Elliott loss process: the channel moves between a good and a bad state from one
/// datagram to the next, and each state loses datagrams at its own rate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Loss {
    /// Chance, per datagram, that a good channel turns bad.
    pub good_to_bad: f64,
    /// Chance, per datagram, that a bad channel turns good again (1 / mean burst length).
    pub bad_to_good: f64,
    /// Share of datagrams lost while good.
    pub in_good: f64,
    /// Share lost while bad.
    pub in_bad: f64,
}

impl Loss {
    /// No loss.
    pub const NONE: Loss = Loss {
        good_to_bad: 0.0,
        bad_to_good: 1.0,
        in_good: 0.0,
        in_bad: 0.0,
    };

    /// Each datagram lost with chance `share`, whatever came before.
    pub fn independent(share: f64) -> Self {
        Self {
            in_good: share,
            in_bad: share,
            ..Self::NONE
        }
    }

    /// Bursts of loss: `share` of datagrams lost on the whole, in bursts of `burst` datagrams
    /// on average (the bad state loses all it carries).
    pub fn bursty(share: f64, burst: f64) -> Self {
        let bad_to_good = 1.0 / burst.max(1.0);
        Self {
            good_to_bad: share * bad_to_good / (1.0 - share).max(1e-9),
            bad_to_good,
            in_good: 0.0,
            in_bad: 1.0,
        }
    }

    /// The share of datagrams lost in the long run.
    pub fn mean(&self) -> f64 {
        let moving = self.good_to_bad + self.bad_to_good;
        let bad = if moving > 0.0 {
            self.good_to_bad / moving
        } else {
            0.0
        };
        (1.0 - bad) * self.in_good + bad * self.in_bad
    }
}

/// How one direction of the link behaves.
#[derive(Clone, Debug, PartialEq)]
pub struct ChannelConfig {
    /// Loss on the air.
    pub loss: Loss,
    /// One-way delay (s).
    pub delay: f64,
    /// Delay varies uniformly within ± this (s).
    pub jitter: f64,
    /// Share of datagrams let out of order (their own jittered delay, not held behind the one
    /// before).
    pub reorder: f64,
    /// What the link carries (bit/s); None: as fast as offered.
    pub rate: Option<f64>,
    /// The sender's queue (bytes): a datagram that would overfill it is dropped.
    pub queue: usize,
    /// Bytes the link adds to each datagram (IP and UDP headers), counted against the rate.
    pub overhead: usize,
    /// Times nothing gets through: (start, length), s from the link's start.
    pub outages: Vec<(f64, f64)>,
}

impl Default for ChannelConfig {
    /// A perfect link.
    fn default() -> Self {
        Self {
            loss: Loss::NONE,
            delay: 0.0,
            jitter: 0.0,
            reorder: 0.0,
            rate: None,
            queue: usize::MAX,
            overhead: 28,
            outages: Vec::new(),
        }
    }
}

/// What became of a datagram.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Fate {
    /// It arrives at this time (s).
    Arrives(f64),
    /// Lost on the air.
    Lost,
    /// Dropped: the sender's queue was full.
    QueueFull,
    /// Dropped: the link was out.
    Outage,
}

/// A small, seeded random source (SplitMix64): the same seed, the same link.
#[derive(Clone, Debug)]
struct Draws(u64);

impl Draws {
    /// A number uniform in [0, 1).
    fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// One direction of the link as it runs.
#[derive(Clone, Debug)]
pub struct Channel {
    config: ChannelConfig,
    draws: Draws,
    bad: bool,
    /// When the link has sent everything queued so far (s).
    free_at: f64,
    /// Datagrams in the queue: when each has left it, and its size.
    queued: std::collections::VecDeque<(f64, usize)>,
    queued_bytes: usize,
    /// The latest arrival of an in-order datagram (s).
    last_arrival: f64,
}

impl Channel {
    /// A link behaving as `config` says, its chance drawn from `seed`.
    pub fn new(config: ChannelConfig, seed: u64) -> Self {
        Self {
            config,
            draws: Draws(seed),
            bad: false,
            free_at: 0.0,
            queued: std::collections::VecDeque::new(),
            queued_bytes: 0,
            last_arrival: 0.0,
        }
    }

    /// How the link behaves.
    pub fn config(&self) -> &ChannelConfig {
        &self.config
    }

    /// Bytes waiting in the sender's queue at `now` (s).
    pub fn backlog(&mut self, now: f64) -> usize {
        self.drain(now);
        self.queued_bytes
    }

    /// How long a datagram offered at `now` (s) waits behind those queued before it (s).
    pub fn queue_wait(&mut self, now: f64) -> f64 {
        self.drain(now);
        if self.queued.is_empty() {
            0.0
        } else {
            (self.free_at - now).max(0.0)
        }
    }

    fn drain(&mut self, now: f64) {
        while let Some(&(left, bytes)) = self.queued.front() {
            if left > now {
                break;
            }
            self.queued.pop_front();
            self.queued_bytes -= bytes;
        }
    }

    /// A datagram of `bytes` offered at `now` (s, never earlier than the last offer): its fate.
    pub fn offer(&mut self, now: f64, bytes: usize) -> Fate {
        let c = &self.config;
        if c.outages
            .iter()
            .any(|&(start, length)| now >= start && now < start + length)
        {
            return Fate::Outage;
        }
        self.drain(now);
        let size = bytes + self.config.overhead;
        let sent = match self.config.rate {
            Some(rate) => {
                if self.queued_bytes + size > self.config.queue {
                    return Fate::QueueFull;
                }
                let left = self.free_at.max(now) + size as f64 * 8.0 / rate;
                self.free_at = left;
                self.queued.push_back((left, size));
                self.queued_bytes += size;
                left
            }
            None => now,
        };
        // The air's state moves on with every datagram sent, lost or not.
        let turn = self.draws.uniform();
        let loss = self.config.loss;
        self.bad = if self.bad {
            turn >= loss.bad_to_good
        } else {
            turn < loss.good_to_bad
        };
        let lost_share = if self.bad { loss.in_bad } else { loss.in_good };
        if self.draws.uniform() < lost_share {
            return Fate::Lost;
        }
        let jitter = self.config.jitter * (2.0 * self.draws.uniform() - 1.0);
        let arrives = sent + (self.config.delay + jitter).max(0.0);
        if self.draws.uniform() < self.config.reorder {
            return Fate::Arrives(arrives);
        }
        self.last_arrival = self.last_arrival.max(arrives);
        Fate::Arrives(self.last_arrival)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(config: ChannelConfig, seed: u64, n: usize, every: f64, bytes: usize) -> Vec<Fate> {
        let mut c = Channel::new(config, seed);
        (0..n).map(|i| c.offer(i as f64 * every, bytes)).collect()
    }

    #[test]
    fn bursty_loss_loses_its_share_in_bursts_of_its_length() {
        let loss = Loss::bursty(0.1, 4.0);
        assert!((loss.mean() - 0.1).abs() < 1e-12);
        let config = ChannelConfig {
            loss,
            ..ChannelConfig::default()
        };
        let fates = run(config.clone(), 7, 200_000, 0.001, 100);
        let lost: Vec<bool> = fates.iter().map(|f| *f == Fate::Lost).collect();
        let share = lost.iter().filter(|l| **l).count() as f64 / lost.len() as f64;
        assert!((share - 0.1).abs() < 0.01, "{share}");
        let bursts = lost.windows(2).filter(|w| w[1] && !w[0]).count();
        let mean_burst = lost.iter().filter(|l| **l).count() as f64 / bursts as f64;
        assert!((mean_burst - 4.0).abs() < 0.4, "{mean_burst}");
        // Independent loss of the same share comes in bursts of about one.
        let fates = run(
            ChannelConfig {
                loss: Loss::independent(0.1),
                ..ChannelConfig::default()
            },
            7,
            200_000,
            0.001,
            100,
        );
        let lost: Vec<bool> = fates.iter().map(|f| *f == Fate::Lost).collect();
        let bursts = lost.windows(2).filter(|w| w[1] && !w[0]).count();
        let mean_burst = lost.iter().filter(|l| **l).count() as f64 / bursts as f64;
        assert!(mean_burst < 1.3, "{mean_burst}");
        // The same seed, the same link; another seed, another.
        assert_eq!(
            run(config.clone(), 3, 1000, 0.01, 10),
            run(config.clone(), 3, 1000, 0.01, 10)
        );
        assert_ne!(
            run(config.clone(), 3, 1000, 0.01, 10),
            run(config, 4, 1000, 0.01, 10)
        );
    }

    #[test]
    fn a_capped_link_carries_its_rate_and_drops_what_overfills_its_queue() {
        // 1 Mbit/s with a 64 kB queue, offered 2 Mbit/s of 1000-byte datagrams for 2 s.
        let config = ChannelConfig {
            rate: Some(1e6),
            queue: 64_000,
            overhead: 0,
            delay: 0.1,
            ..ChannelConfig::default()
        };
        let fates = run(config, 1, 500, 0.004, 1000);
        let arrived: Vec<f64> = fates
            .iter()
            .filter_map(|f| match f {
                Fate::Arrives(t) => Some(*t),
                _ => None,
            })
            .collect();
        let full = fates.iter().filter(|f| **f == Fate::QueueFull).count();
        // What the link sent in the 2 s (8 ms a datagram) and what its queue held at the end.
        assert!((300..=320).contains(&arrived.len()), "{}", arrived.len());
        assert_eq!(full, 500 - arrived.len());
        assert!(
            arrived.windows(2).all(|w| w[1] - w[0] >= 0.008 - 1e-9),
            "faster than the link"
        );
        // The first waits for nothing but its own sending and the delay.
        assert!((arrived[0] - 0.108).abs() < 1e-9, "{}", arrived[0]);
        // A full queue holds 64 kB: at most 0.512 s of waiting.
        let last = fates
            .iter()
            .rposition(|f| matches!(f, Fate::Arrives(_)))
            .unwrap();
        let Fate::Arrives(t) = fates[last] else {
            unreachable!()
        };
        assert!(t - last as f64 * 0.004 <= 0.512 + 0.008 + 0.1 + 1e-9);
    }

    #[test]
    fn nothing_passes_an_outage_and_order_is_kept_unless_reordered() {
        let config = ChannelConfig {
            outages: vec![(1.0, 0.5)],
            delay: 0.15,
            jitter: 0.05,
            ..ChannelConfig::default()
        };
        let fates = run(config.clone(), 2, 300, 0.01, 100);
        for (i, f) in fates.iter().enumerate() {
            let t = i as f64 * 0.01;
            assert_eq!(*f == Fate::Outage, (1.0..1.5).contains(&t), "{t}: {f:?}");
        }
        let times = |fates: &[Fate]| -> Vec<f64> {
            fates
                .iter()
                .filter_map(|f| match f {
                    Fate::Arrives(t) => Some(*t),
                    _ => None,
                })
                .collect()
        };
        let arrived = times(&fates);
        assert!(arrived.windows(2).all(|w| w[0] <= w[1]), "out of order");
        assert!(arrived.iter().all(|t| *t >= 0.1));
        let reordered = times(&run(
            ChannelConfig {
                reorder: 0.2,
                ..config
            },
            2,
            300,
            0.01,
            100,
        ));
        assert!(reordered.windows(2).any(|w| w[0] > w[1]), "never reordered");
    }
}
