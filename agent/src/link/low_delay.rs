//! A congestion controller that keeps the radio's queue short.
//!
//! A robot's radio at the edge of its range carries a few hundred kbit/s into a buffer of tens of
//! kilobytes. A loss-based controller (Cubic, NewReno) fills that buffer before it backs off, so
//! every pose, ack and e-stop answer waits behind up to half a second of map tiles; and it takes
//! the radio's random losses for congestion, so bulk data crawls. This one (after LEDBAT,
//! RFC 6817) steers by the queue it builds: the queueing delay is the round trip of the latest
//! packets (their least, which filters the radio's jitter) above the least round trip of the
//! last half minute (the path with an empty queue). The window grows while that delay is under
//! [`TARGET`] and shrinks in proportion once it is over. A loss halves the window only when the
//! queue was building (the buffer overflowing); a loss with an empty queue is the air's, and
//! costs a tenth.
//!
//! quinn (0.11) sends no ACK while its window is full and it has data waiting: the ACK rides
//! in the packet the window holds back. On a lossy radio both ends can be shut out at once —
//! each waits for the other's ACKs to free its window, neither may send them — and only QUIC's
//! probes, backing off to seconds, break it: the link dies of silence. So a window shut with
//! nothing heard or sent for a round trip lets one packet out (with its ACKs) each round trip.

use quinn::congestion::{Controller, ControllerFactory};
use quinn_proto::RttEstimator;
use std::any::Any;
use std::collections::VecDeque;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The queueing delay the controller aims at. The pose's own latency may exceed the radio's
/// delay by 50 ms at most: half of that for the queue, the rest for the radio's jitter seen
/// through the filter.
pub const TARGET: Duration = Duration::from_millis(25);

/// How long the least round trip is remembered: the path's empty-queue delay may change (the
/// robot drives behind a wall, the radio drops its rate), and half a minute later it is learnt.
const BASE_MEMORY: Duration = Duration::from_secs(30);

/// The base is kept as the least of each of these spans...
const BASE_BUCKET: Duration = Duration::from_secs(1);

/// ...and is the least but this many of those (but a quarter of them at most, while they are
/// few): a jitter's rare deep draw is not the empty queue's delay, and the least of a second's
/// round trips is comparable with the least of the latest ones.
const BASE_SKIP: usize = 4;

/// The latest round trips are those of this share of the smoothed round trip (at least
/// [`MIN_FILTER`]): enough packets for their least to see through the jitter, recent enough
/// to follow the queue.
const FILTER_SHARE: f64 = 1.0;

/// The shortest span of the latest round trips.
const MIN_FILTER: Duration = Duration::from_millis(50);

/// The fewest latest round trips: the least of 32 draws of a jitter is within a thirtieth of its
/// range, on average, of the jitter's floor.
const LATEST_SAMPLES: usize = 32;

/// Window growth per round trip at no queue, as a share of the window, before the first time the
/// queue reached the target (a quick start) and after it.
const STARTUP_GAIN: f64 = 1.0;
const GAIN: f64 = 0.25;

/// Window shrink per round trip at twice the target, as a share of the window.
const BACK_OFF: f64 = 0.25;

/// The least window (packets): enough for the poses (40 a second) and the acks of control to go
/// on at a round trip of half a second whatever the bulk data does.
const MINIMUM_PACKETS: u64 = 8;

/// What a loss leaves of the window when the queue was building (the buffer overflowed) and
/// when it was empty (the air lost it).
const OVERFLOW_LOSS: f64 = 0.5;
const AIR_LOSS: f64 = 0.9;

/// How long the most bytes in flight is remembered.
const PEAK_MEMORY: Duration = Duration::from_secs(1);

/// The window quinn starts from (bytes), as its own controllers do.
const INITIAL_WINDOW: u64 = 14_720;

/// The round trip assumed before the first is measured (QUIC's initial RTT).
const INITIAL_RTT: Duration = Duration::from_millis(333);

/// A shut window lets a packet out after this long without an ACK heard or a packet sent, at
/// the least (the round trip, when longer).
const SHUT_OUT_AFTER: Duration = Duration::from_millis(50);

/// Builds a [`LowDelay`] controller for each connection.
#[derive(Clone, Copy, Debug, Default)]
pub struct LowDelayConfig;

impl ControllerFactory for LowDelayConfig {
    fn build(self: Arc<Self>, now: Instant, current_mtu: u16) -> Box<dyn Controller> {
        Box::new(LowDelay::new(now, current_mtu))
    }
}

/// The controller's state for one connection.
#[derive(Clone, Debug)]
pub struct LowDelay {
    window: f64,
    mtu: u64,
    /// The least round trip of each [`BASE_BUCKET`], newest last: (bucket start, least).
    base: VecDeque<(Instant, Duration)>,
    /// The latest round trips: (number, ack time, round trip).
    latest: VecDeque<(u64, Instant, Duration)>,
    /// Round trips sampled so far (each one's number).
    samples: u64,
    /// Their sliding minimum: the latest ones that no later one undercuts, increasing from front
    /// to back (the least is at the front, found without a scan on every ack).
    latest_least: VecDeque<(u64, Duration)>,
    /// Losses of packets sent before this are of the same event.
    recovery_start: Instant,
    /// Whether the queue has reached the target yet.
    started: bool,
    /// The most bytes in flight lately, and since when that is counted.
    peak_in_flight: (u64, Instant),
    /// Bytes in flight: quinn's count at the last ACK, plus what went since, less what was lost.
    /// ACK-only packets count too (quinn does not count them): an overestimate until the next
    /// ACK, which at most makes the silence grant a packet larger.
    in_flight: u64,
    /// The last ACK heard or packet sent.
    last_activity: Instant,
    smoothed_rtt: Duration,
}

impl LowDelay {
    /// A controller for a connection that starts at `now`.
    pub fn new(now: Instant, current_mtu: u16) -> Self {
        Self {
            window: INITIAL_WINDOW as f64,
            mtu: u64::from(current_mtu),
            base: VecDeque::new(),
            latest: VecDeque::new(),
            latest_least: VecDeque::new(),
            samples: 0,
            recovery_start: now,
            started: false,
            peak_in_flight: (0, now),
            in_flight: 0,
            last_activity: now,
            smoothed_rtt: INITIAL_RTT,
        }
    }

    /// The window at `now`: the controller's, or room for one more packet when the window has
    /// been shut with nothing heard or sent for a round trip (see the module's note).
    pub fn window_at(&self, now: Instant) -> u64 {
        let window = self.window as u64;
        let silent = now.saturating_duration_since(self.last_activity);
        if self.in_flight > 0 && silent >= self.smoothed_rtt.max(SHUT_OUT_AFTER) {
            window.max(self.in_flight + 2 * self.mtu)
        } else {
            window
        }
    }

    fn minimum_window(&self) -> f64 {
        (MINIMUM_PACKETS * self.mtu) as f64
    }

    /// The queueing delay now (s): the least of the latest round trips above the base.
    pub fn queueing(&self) -> Option<Duration> {
        let mut minima: Vec<Duration> = self.base.iter().map(|b| b.1).collect();
        minima.sort_unstable();
        let base = *minima.get(BASE_SKIP.min(minima.len().saturating_sub(1) / 4))?;
        let latest = self.latest_least.front()?.1;
        Some(latest.saturating_sub(base))
    }

    fn sample(&mut self, now: Instant, rtt: Duration, smoothed: Duration) {
        // The base: the least of each bucket, for the last half minute.
        match self.base.back_mut() {
            Some((start, least)) if now.duration_since(*start) < BASE_BUCKET => {
                *least = (*least).min(rtt);
            }
            _ => self.base.push_back((now, rtt)),
        }
        while self
            .base
            .front()
            .is_some_and(|(start, _)| now.duration_since(*start) > BASE_MEMORY)
        {
            self.base.pop_front();
        }
        // The latest: those of the filter's span, and never fewer than enough to see through
        // the jitter when packets are few.
        self.samples += 1;
        self.latest.push_back((self.samples, now, rtt));
        while self.latest_least.back().is_some_and(|(_, r)| *r >= rtt) {
            self.latest_least.pop_back();
        }
        self.latest_least.push_back((self.samples, rtt));
        let span = smoothed.mul_f64(FILTER_SHARE).max(MIN_FILTER);
        while self.latest.len() > LATEST_SAMPLES
            && self
                .latest
                .front()
                .is_some_and(|(_, at, _)| now.duration_since(*at) > span)
        {
            if let Some((gone, _, _)) = self.latest.pop_front()
                && self.latest_least.front().is_some_and(|(n, _)| *n == gone)
            {
                self.latest_least.pop_front();
            }
        }
    }

    /// A packet of `bytes` sent at `sent` was acked at `now`, the smoothed round trip being
    /// `smoothed`.
    pub fn acked(
        &mut self,
        now: Instant,
        sent: Instant,
        bytes: u64,
        app_limited: bool,
        smoothed: Duration,
    ) {
        self.last_activity = now;
        self.smoothed_rtt = smoothed;
        self.sample(now, now.duration_since(sent), smoothed);
        let Some(queueing) = self.queueing() else {
            return;
        };
        let off_target = 1.0 - queueing.as_secs_f64() / TARGET.as_secs_f64();
        if off_target <= 0.0 {
            self.started = true;
        }
        // A window the sender does not fill says little about a larger one: it may grow to
        // twice what is in flight (bulk data is paced under the window, on purpose), no more.
        if off_target > 0.0 && app_limited && self.window >= 2.0 * self.peak_in_flight.0 as f64 {
            return;
        }
        // Per acked byte, so that a window's worth of acks is one round trip's change.
        let gain = if off_target > 0.0 {
            if self.started { GAIN } else { STARTUP_GAIN }
        } else {
            BACK_OFF
        };
        let change = gain * off_target.max(-1.0) * bytes as f64;
        self.window = (self.window + change).max(self.minimum_window());
    }
}

impl Controller for LowDelay {
    fn on_sent(&mut self, now: Instant, bytes: u64, _last_packet_number: u64) {
        self.in_flight += bytes;
        self.last_activity = now;
    }

    fn on_end_acks(
        &mut self,
        now: Instant,
        in_flight: u64,
        _app_limited: bool,
        _largest_packet_num_acked: Option<u64>,
    ) {
        self.in_flight = in_flight;
        self.last_activity = now;
        let (peak, since) = self.peak_in_flight;
        self.peak_in_flight = if now.duration_since(since) > PEAK_MEMORY {
            (in_flight, now)
        } else {
            (peak.max(in_flight), since)
        };
    }

    fn on_ack(
        &mut self,
        now: Instant,
        sent: Instant,
        bytes: u64,
        app_limited: bool,
        rtt: &RttEstimator,
    ) {
        self.acked(now, sent, bytes, app_limited, rtt.get());
    }

    fn on_congestion_event(
        &mut self,
        now: Instant,
        sent: Instant,
        is_persistent_congestion: bool,
        lost_bytes: u64,
    ) {
        self.in_flight = self.in_flight.saturating_sub(lost_bytes);
        if is_persistent_congestion {
            self.window = self.minimum_window();
            self.recovery_start = now;
            return;
        }
        // One reduction per round trip of losses.
        if sent <= self.recovery_start {
            return;
        }
        self.recovery_start = now;
        let building = self
            .queueing()
            .is_some_and(|q| q.as_secs_f64() >= TARGET.as_secs_f64() / 2.0);
        let left = if building { OVERFLOW_LOSS } else { AIR_LOSS };
        self.started |= building;
        self.window = (self.window * left).max(self.minimum_window());
    }

    fn on_mtu_update(&mut self, new_mtu: u16) {
        self.mtu = u64::from(new_mtu);
        self.window = self.window.max(self.minimum_window());
    }

    fn window(&self) -> u64 {
        self.window_at(Instant::now())
    }

    fn clone_box(&self) -> Box<dyn Controller> {
        Box::new(self.clone())
    }

    fn initial_window(&self) -> u64 {
        INITIAL_WINDOW
    }

    fn into_any(self: Box<Self>) -> Box<dyn Any> {
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Acks `n` packets of 1200 bytes at `rtt` each, one every `every`, from `at`; the time
    /// after.
    fn ack(c: &mut LowDelay, at: Instant, n: usize, every: Duration, rtt: Duration) -> Instant {
        let mut now = at;
        for _ in 0..n {
            now += every;
            c.acked(now, now - rtt, 1200, false, rtt);
        }
        now
    }

    #[test]
    fn an_empty_queue_grows_the_window_and_a_building_one_shrinks_it() {
        let start = Instant::now();
        let mut c = LowDelay::new(start, 1200);
        let ms = Duration::from_millis;
        let now = ack(&mut c, start, 50, ms(5), ms(200));
        assert!(c.window() > INITIAL_WINDOW * 3, "{}", c.window());
        assert_eq!(c.queueing(), Some(Duration::ZERO));
        // At the target it holds, once the latest round trips are all at it.
        let now = ack(&mut c, now, 100, ms(5), ms(200) + TARGET);
        let held = c.window();
        let now = ack(&mut c, now, 50, ms(5), ms(200) + TARGET);
        assert_eq!(c.window(), held);
        // The queue builds: 100 ms above the base, four times the target.
        ack(&mut c, now, 600, ms(5), ms(300));
        assert!(c.queueing().unwrap() >= ms(99), "{:?}", c.queueing());
        assert!(c.window() < held / 2, "{held} → {}", c.window());
    }

    #[test]
    fn jitter_above_an_empty_queue_is_seen_through() {
        let start = Instant::now();
        let mut c = LowDelay::new(start, 1200);
        // Round trips of 200 to 400 ms, none queued: the filter's least stays near 200.
        let mut now = start;
        let mut worst = Duration::ZERO;
        for i in 0..2000u64 {
            now += Duration::from_millis(5);
            let rtt = Duration::from_millis(200 + (i * 7919) % 200);
            c.acked(now, now - rtt, 1200, false, Duration::from_millis(300));
            if i > 100 {
                worst = worst.max(c.queueing().unwrap());
            }
        }
        assert!(worst < TARGET, "jitter taken for a queue of {worst:?}");
    }

    #[test]
    fn a_loss_on_the_air_costs_a_tenth_and_an_overflow_half() {
        let start = Instant::now();
        let ms = Duration::from_millis;
        let mut c = LowDelay::new(start, 1200);
        let now = ack(&mut c, start, 50, ms(5), ms(200));
        let before = c.window();
        c.on_congestion_event(now, now - ms(10), false, 1200);
        assert_eq!(c.window(), (before as f64 * AIR_LOSS) as u64);
        // More losses of the same round trip cost nothing more.
        c.on_congestion_event(now + ms(5), now - ms(20), false, 1200);
        assert_eq!(c.window(), (before as f64 * AIR_LOSS) as u64);
        let now = ack(&mut c, now, 100, ms(5), ms(240));
        let before = c.window();
        c.on_congestion_event(now, now - ms(1), false, 1200);
        assert_eq!(c.window(), (before as f64 * OVERFLOW_LOSS) as u64);
        c.on_congestion_event(now + ms(1), now, true, 12000);
        assert_eq!(c.window(), MINIMUM_PACKETS * 1200);
    }

    #[test]
    fn a_window_shut_in_silence_lets_one_packet_out_each_round_trip() {
        let start = Instant::now();
        let ms = Duration::from_millis;
        let mut c = LowDelay::new(start, 1200);
        let now = ack(&mut c, start, 50, ms(5), ms(800));
        let window = c.window_at(now);
        // The window fills; every packet in it is lost on the air (a burst at its tail).
        c.on_end_acks(now, 0, false, None);
        c.on_sent(now, window, 1);
        assert_eq!(
            c.window_at(now + ms(400)),
            window,
            "shut: an ack may still come"
        );
        // A round trip without a word: room for one packet, with its ACKs.
        let opened = c.window_at(now + ms(801));
        assert_eq!(opened, window + 2 * 1200);
        c.on_sent(now + ms(801), 1200, 2);
        assert_eq!(
            c.window_at(now + ms(802)),
            window,
            "one packet, then shut again"
        );
        assert!(
            c.window_at(now + ms(1602)) > window + 1200,
            "and one a round trip later"
        );
        // An ack frees the window: back to the controller's own.
        c.on_end_acks(now + ms(1700), window / 2, false, Some(3));
        assert_eq!(c.window_at(now + ms(1800)), c.window as u64);
    }
}
