//! The sensor's clock mapped onto the host's. A Hokuyo stamps each scan with its own
//! millisecond counter (24 bits: it wraps every 4.66 h), which runs from its own power-on and at
//! its own rate. A scan reaches the host some milliseconds later, by a delay that jitters with
//! USB and network load. Stamping a scan with its arrival would carry that jitter into the
//! map; stamping it from the sensor's counter does not, once the counter's offset and drift
//! against the host clock are known:
//!
//! - the `TM` handshake at start reads the counter between a request and its reply; the
//!   middle of the shortest round trips gives the offset (the reply is immediate);
//! - then every scan's arrival is a sample of counter → host time plus a delay that is never
//!   negative. The least-delayed arrivals lie on a line whose slope is the drift, fitted over
//!   windows of them; its height (the sweep and the transport's least delay) says nothing of
//!   the offset, which stays the handshake's. A scan's host time is the handshake's offset
//!   carried along the fitted drift.
//! - a reconnection makes a new handshake; if the counter ran on meanwhile (a pulled cable,
//!   not a power cycle) the windows are kept, so the drift stays as well known as it was.

use std::collections::VecDeque;

/// The counter's period (ms).
const WRAP_MS: i64 = 1 << 24;

/// Seconds of arrivals in each window whose least-delayed one is kept for the fit.
const WINDOW_S: f64 = 1.0;

/// Windows kept for the fit (the latest ones): ten minutes. Long enough to see a drift of a
/// few parts per million, short enough to follow its change with temperature.
const WINDOWS: usize = 600;

/// Windows needed before the drift is fitted (before that the counter is taken to run at the
/// host's rate).
const MIN_WINDOWS: usize = 5;

/// Undoes the counter's wrap-around: milliseconds since the counter's first reading, on.
#[derive(Clone, Debug, Default)]
pub struct Unwrapper {
    last: Option<u32>,
    turns: i64,
}

impl Unwrapper {
    /// The counter reading `raw` (ms, 24 bits) as a count that does not wrap.
    pub fn unwrap(&mut self, raw: u32) -> i64 {
        let raw = i64::from(raw) & (WRAP_MS - 1);
        if let Some(last) = self.last {
            // Backwards by more than half the period: it wrapped.
            if raw - i64::from(last) < -WRAP_MS / 2 {
                self.turns += 1;
            } else if raw - i64::from(last) > WRAP_MS / 2 && self.turns > 0 {
                self.turns -= 1;
            }
        }
        self.last = Some(raw as u32);
        raw + self.turns * WRAP_MS
    }
}

/// One `TM1` exchange: host times the request left and the reply came (s), and the counter
/// it read (ms, unwrapped).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Handshake {
    /// Host time the request was sent (s).
    pub sent: f64,
    /// Host time the reply arrived (s).
    pub received: f64,
    /// The counter in the reply (ms).
    pub counter_ms: i64,
}

/// The shortest round trip of a handshake (s; infinite if there were no exchanges).
pub fn shortest_trip(exchanges: &[Handshake]) -> f64 {
    exchanges
        .iter()
        .map(|h| h.received - h.sent)
        .fold(f64::INFINITY, f64::min)
}

/// The sensor's counter → host time, estimated.
#[derive(Clone, Debug)]
pub struct SensorClock {
    /// Host time less counter at the handshake (s).
    handshake_offset: f64,
    /// The counter (s) at the handshake.
    anchor: f64,
    /// Host seconds per counter second, less one (the drift; 50 ppm fast is about -5e-5),
    /// before the fit has enough windows: none, or the one kept across a reconnection.
    prior_drift: f64,
    /// Per window: its first counter value (s) and its least-delayed arrival (counter s,
    /// arrival − counter s).
    windows: VecDeque<(f64, (f64, f64))>,
    /// The slope of the line through the least-delayed arrivals: the drift.
    fitted_drift: Option<f64>,
}

/// A new handshake within this of where the old clock puts it is the same counter run on (s).
const SAME_COUNTER: f64 = 0.05;

impl SensorClock {
    /// The clock from a `TM` handshake: the offset from the middle of the shortest round
    /// trips. `None` if there were none.
    pub fn from_handshake(exchanges: &[Handshake]) -> Option<Self> {
        let shortest = shortest_trip(exchanges);
        if !shortest.is_finite() {
            return None;
        }
        // The round trips within 0.5 ms of the shortest: their middles, less the counter, are
        // the offset each. The counter reads whole milliseconds (floored), so the mean of a few
        // is better than any one; and scans are floored alike, so the floor cancels.
        let good: Vec<f64> = exchanges
            .iter()
            .filter(|h| h.received - h.sent <= shortest + 5e-4)
            .map(|h| 0.5 * (h.sent + h.received) - h.counter_ms as f64 * 1e-3)
            .collect();
        let handshake_offset = good.iter().sum::<f64>() / good.len() as f64;
        let anchor = exchanges.last().map_or(0.0, |h| h.counter_ms as f64 * 1e-3);
        Some(Self {
            handshake_offset,
            anchor,
            prior_drift: 0.0,
            windows: VecDeque::new(),
            fitted_drift: None,
        })
    }

    /// The clock kept across a reconnection: the offset is taken afresh from a new handshake
    /// and the drift (the crystal's) is kept; if the counter ran on meanwhile (the new offset
    /// is where this clock puts it), so are the arrivals it was fitted to.
    pub fn rebased(&self, exchanges: &[Handshake]) -> Option<Self> {
        let mut fresh = Self::from_handshake(exchanges)?;
        fresh.prior_drift = self.drift();
        let predicted = self.host_time(fresh.anchor) - fresh.anchor;
        if (predicted - fresh.handshake_offset).abs() < SAME_COUNTER {
            fresh.windows = self.windows.clone();
            fresh.fitted_drift = self.fitted_drift;
        }
        Some(fresh)
    }

    /// The estimated drift (host seconds per counter second, less one).
    pub fn drift(&self) -> f64 {
        self.fitted_drift.unwrap_or(self.prior_drift)
    }

    /// The estimated host time at counter zero (s).
    pub fn offset(&self) -> f64 {
        self.host_time(0.0)
    }

    /// Takes a scan that arrived at host time `arrival` (s) with counter `counter_ms`
    /// (unwrapped), and returns its host time.
    pub fn stamp(&mut self, counter_ms: i64, arrival: f64) -> f64 {
        let counter = counter_ms as f64 * 1e-3;
        let sample = (counter, arrival - counter);
        match self.windows.back_mut() {
            Some((start, least)) if counter - *start < WINDOW_S => {
                if sample.1 < least.1 {
                    *least = sample;
                }
            }
            _ => {
                self.windows.push_back((counter, sample));
                if self.windows.len() > WINDOWS {
                    self.windows.pop_front();
                }
                self.refit();
            }
        }
        self.host_time(counter)
    }

    /// The host time (s) of counter `counter` (s) as the clock now stands.
    pub fn host_time(&self, counter: f64) -> f64 {
        counter + self.handshake_offset + self.drift() * (counter - self.anchor)
    }

    /// Fits the line over the finished windows (the latest is still filling).
    fn refit(&mut self) {
        let n = self.windows.len().saturating_sub(1);
        if n < MIN_WINDOWS {
            return;
        }
        let x0 = self.windows[0].1.0;
        let (mut sx, mut sy, mut sxx, mut sxy) = (0.0, 0.0, 0.0, 0.0);
        for &(_, (x, y)) in self.windows.iter().take(n) {
            let x = x - x0;
            sx += x;
            sy += y;
            sxx += x * x;
            sxy += x * y;
        }
        let count = n as f64;
        let det = count * sxx - sx * sx;
        if det.abs() < 1e-12 {
            return;
        }
        self.fitted_drift = Some((count * sxy - sx * sy) / det);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_counter_unwraps_across_its_24_bits() {
        let mut u = Unwrapper::default();
        assert_eq!(u.unwrap(16_777_000), 16_777_000);
        assert_eq!(u.unwrap(100), 16_777_316);
        assert_eq!(u.unwrap(5000), 16_782_216);
    }

    /// A counter offset by 0.3 s and running 50 ppm fast; scans every 25 ms arriving 19 ms
    /// (the sweep) plus a jitter of up to 4 ms later.
    #[test]
    fn offset_and_drift_are_found_to_a_millisecond_within_a_minute() {
        let offset = -0.3; // host time at counter zero
        let rate = 1.0 + 50e-6; // counter seconds per host second
        let counter_at = |host: f64| (((host - offset) * rate) * 1000.0).floor() as i64;
        let mut state = 12345u64;
        let mut jitter = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let exchanges: Vec<Handshake> = (0..10)
            .map(|k| {
                let sent = 0.01 * k as f64;
                let trip = 1e-4 + 2e-4 * jitter();
                Handshake {
                    sent,
                    received: sent + trip,
                    counter_ms: counter_at(sent + 0.5 * trip),
                }
            })
            .collect();
        let mut clock = SensorClock::from_handshake(&exchanges).unwrap();
        let mut worst_late = 0.0f64;
        for k in 0..2400 {
            let taken = 0.2 + 0.025 * k as f64;
            let arrival = taken + 0.019 + 0.004 * jitter();
            let stamp = clock.stamp(counter_at(taken), arrival);
            assert!(stamp < arrival, "a scan is never stamped after it arrived");
            if taken > 50.0 {
                worst_late = worst_late.max((stamp - taken).abs());
            }
        }
        let drift_truth = 1.0 / rate - 1.0;
        assert!(
            (clock.drift() - drift_truth).abs() < 5e-6,
            "drift {:.1} ppm, truly {:.1}",
            clock.drift() * 1e6,
            drift_truth * 1e6
        );
        assert!(worst_late < 1e-3, "stamp error {:.2} ms", worst_late * 1e3);
    }

    fn handshake_at(host: f64, counter_at: &dyn Fn(f64) -> i64) -> Vec<Handshake> {
        (0..10)
            .map(|k| {
                let sent = host + 0.01 * k as f64;
                Handshake {
                    sent,
                    received: sent + 2e-4,
                    counter_ms: counter_at(sent + 1e-4),
                }
            })
            .collect()
    }

    #[test]
    fn a_reconnection_keeps_the_drift_fit_if_the_counter_ran_on_and_drops_it_if_not() {
        let rate = 1.0 + 50e-6;
        let counter_at = |host: f64| (((host + 0.3) * rate) * 1000.0).floor() as i64;
        let mut clock = SensorClock::from_handshake(&handshake_at(0.0, &counter_at)).unwrap();
        for k in 0..1200 {
            let taken = 0.2 + 0.025 * k as f64;
            clock.stamp(counter_at(taken), taken + 0.02);
        }
        let fitted = clock.drift();
        assert!((fitted + 50e-6).abs() < 5e-6, "{fitted}");
        // The cable pulled for 3 s: the same counter, the fit carried on.
        let again = clock.rebased(&handshake_at(33.0, &counter_at)).unwrap();
        assert_eq!(again.windows.len(), clock.windows.len());
        assert_eq!(again.drift(), fitted);
        let taken = 40.0;
        let stamp = again.host_time(counter_at(taken) as f64 * 1e-3);
        assert!((stamp - taken).abs() < 1e-3, "{stamp}");
        // Power lost: the counter starts again from zero; only the drift is kept as a prior.
        let restarted = |host: f64| (((host - 33.0) * rate) * 1000.0).floor() as i64;
        let fresh = clock.rebased(&handshake_at(33.0, &restarted)).unwrap();
        assert!(fresh.windows.is_empty());
        assert_eq!(fresh.drift(), fitted);
        let stamp = fresh.host_time(restarted(40.0) as f64 * 1e-3);
        assert!((stamp - 40.0).abs() < 1e-3, "{stamp}");
    }
}
