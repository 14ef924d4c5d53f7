//! Real devices push their readings on their own threads at their own rates (a laser at 40 Hz,
//! an IMU at 200 Hz, a camera when it has a frame). The [`Merger`] hands them to the loop in time
//! order: it holds an event until every source that is talking has sent something at least as
//! late, but never longer than a bounded wait, so one slow source delays the rest by at most that
//! much. A source silent for longer than its timeout is reported once as quiet (the loop stops
//! the robot) and no longer waited for until it speaks again; one whose thread has ended is
//! reported quiet for good.
//!
//! Events that are no reading (quiet, idle, a device's notice) are said at one time: the
//! longest source timeout before now, and never before the latest event handed on. A reading
//! on its way longer than its source's timeout would have made that source quiet; any shorter
//! still comes after them, so the loop's clock never goes back. One that does not is counted
//! as late.

use super::PlatformEvent;
use crate::sense::SensorEvent;
use proto::messages::Severity;
use std::collections::VecDeque;
use std::sync::mpsc::{
    Receiver, RecvTimeoutError, Sender, SyncSender, TryRecvError, channel, sync_channel,
};
use std::time::{Duration, Instant};

/// Readings a source may have waiting before its thread blocks.
const QUEUE: usize = 256;

/// How far behind the newest scan an older one waiting for the loop may be, for every real
/// laser: when the loop falls behind (a hard scan to match, a slow machine), older ones are
/// dropped (told the operators) rather than acted on seconds late. At 0.5 m/s the robot moves
/// 7.5 cm in that time.
pub const LASER_STALE_AFTER: Duration = Duration::from_millis(150);

/// One device's sending end: its thread pushes readings into it.
pub type SourceSender = SyncSender<SensorEvent>;

/// What a device's driver says for the operators (connected, lost, back, a damaged reply).
#[derive(Clone, Debug, PartialEq)]
pub struct Notice {
    /// The device (as [`SensorEvent::source`] names it).
    pub source: &'static str,
    /// How much it matters.
    pub severity: Severity,
    /// What happened, in words.
    pub text: String,
}

struct Source {
    name: &'static str,
    events: Receiver<SensorEvent>,
    timeout: Duration,
    /// Readings taken off the channel, in arrival order.
    waiting: VecDeque<SensorEvent>,
    last_heard: Instant,
    quiet: bool,
    ended: bool,
    /// Drop waiting readings older than the newest by more than this (s): a live sensor's
    /// backlog is stale, and the robot must act on what it sees now; None: keep all.
    stale_after: Option<f64>,
    /// Readings dropped so, and how many of them were told the operators.
    dropped: u64,
    dropped_told: u64,
    /// Whether the merger holds others' readings for this source's: not for one that speaks
    /// seldom (a camera passing on a frame a second), which would hold every scan back.
    ordered: bool,
}

impl Source {
    /// Takes what the channel holds without waiting.
    fn take(&mut self, now: Instant) {
        loop {
            match self.events.try_recv() {
                Ok(e) => {
                    self.waiting.push_back(e);
                    self.heard(now);
                }
                Err(TryRecvError::Empty) => return,
                Err(TryRecvError::Disconnected) => {
                    self.ended = true;
                    return;
                }
            }
        }
    }

    fn heard(&mut self, now: Instant) {
        self.last_heard = now;
        self.quiet = false;
    }

    /// Whether the merger must wait for this source before handing on an event.
    fn awaited(&self) -> bool {
        self.ordered && !self.quiet && !self.ended && self.waiting.is_empty()
    }
}

/// Merges pushed sources into one time-ordered stream.
pub struct Merger {
    sources: Vec<Source>,
    max_wait: Duration,
    /// When the oldest event now held arrived, and so how long it has waited.
    holding_since: Option<Instant>,
    /// The robot clock: seconds since the merger started, for quiet events.
    started: Instant,
    /// Events handed on that were older than one handed on before them (a source's reading
    /// arrived after the bounded wait let a later one through).
    pub late: u64,
    last_time: f64,
    /// Say [`PlatformEvent::Idle`] when nothing was handed on for this long.
    idle_after: Option<Duration>,
    /// When the last event was handed on.
    last_out: Instant,
    /// The devices' notices, and the end their drivers send into.
    notices: Receiver<Notice>,
    notify: Sender<Notice>,
    /// When dropped readings were last told.
    drops_told_at: Option<Instant>,
}

/// Dropped readings are told the operators at most this often.
pub const DROPS_TOLD_EVERY: Duration = Duration::from_secs(2);

impl Merger {
    /// A merger that holds an event at most `max_wait` for the other sources.
    pub fn new(max_wait: Duration) -> Self {
        Self::with_origin(max_wait, Instant::now())
    }

    /// A merger whose robot clock reads 0 at `origin`: the instant the devices' drivers stamp
    /// their readings from, so that quiet events and readings share one clock.
    pub fn with_origin(max_wait: Duration, origin: Instant) -> Self {
        let (notify, notices) = channel();
        Self {
            notices,
            notify,
            sources: Vec::new(),
            max_wait,
            holding_since: None,
            started: origin,
            late: 0,
            last_time: f64::NEG_INFINITY,
            idle_after: None,
            last_out: origin,
            drops_told_at: None,
        }
    }

    /// Says [`PlatformEvent::Idle`] whenever nothing was handed on for `period`: the loop
    /// keeps stepping (serving stations, holding commands) while every sensor is silent.
    pub fn idle_after(mut self, period: Duration) -> Self {
        self.idle_after = Some(period);
        self
    }

    /// Adds a source named `name` (as [`SensorEvent::source`] names its readings) that is quiet
    /// after `timeout` without a reading; its thread sends into the returned end.
    pub fn add_source(&mut self, name: &'static str, timeout: Duration) -> SourceSender {
        let (sender, events) = sync_channel(QUEUE);
        self.sources.push(Source {
            name,
            events,
            timeout,
            waiting: VecDeque::new(),
            last_heard: Instant::now(),
            quiet: false,
            ended: false,
            stale_after: None,
            dropped: 0,
            dropped_told: 0,
            ordered: true,
        });
        sender
    }

    /// Adds a source as [`Merger::add_source`] does that speaks seldom (a camera's frame now and
    /// then): its readings go out in time order with what is held, but nothing is held waiting
    /// for it, so a frame may come after later scans (counted in [`Merger::late`]).
    pub fn add_occasional_source(&mut self, name: &'static str, timeout: Duration) -> SourceSender {
        let sender = self.add_source(name, timeout);
        if let Some(source) = self.sources.last_mut() {
            source.ordered = false;
        }
        sender
    }

    /// Adds a source as [`Merger::add_source`] does, whose waiting readings more than
    /// `stale_after` older than its newest are dropped: when the loop falls behind (a hard scan
    /// to match) they are counted and told the operators (at most every
    /// [`DROPS_TOLD_EVERY`]), so that the robot acts on what its sensor sees now rather than
    /// on a backlog of seconds. A burst of readings close in time is kept whole.
    pub fn add_live_source(
        &mut self,
        name: &'static str,
        timeout: Duration,
        stale_after: Duration,
    ) -> SourceSender {
        let sender = self.add_source(name, timeout);
        if let Some(source) = self.sources.last_mut() {
            source.stale_after = Some(stale_after.as_secs_f64());
        }
        sender
    }

    /// Readings dropped from each live source's backlog so far.
    pub fn dropped(&self) -> Vec<(&'static str, u64)> {
        self.sources
            .iter()
            .filter(|s| s.stale_after.is_some())
            .map(|s| (s.name, s.dropped))
            .collect()
    }

    /// Drops what a live source holds beyond what it keeps; a notice when drops are due to be
    /// told.
    fn shed(&mut self, now: Instant) -> Option<Notice> {
        let due = self
            .drops_told_at
            .is_none_or(|t| now - t >= DROPS_TOLD_EVERY);
        let mut notice = None;
        for s in &mut self.sources {
            let Some(stale) = s.stale_after else { continue };
            let Some(newest) = s.waiting.back().map(SensorEvent::time) else {
                continue;
            };
            while s.waiting.front().is_some_and(|e| newest - e.time() > stale) {
                s.waiting.pop_front();
                s.dropped += 1;
            }
            if due && notice.is_none() && s.dropped > s.dropped_told {
                notice = Some(Notice {
                    source: s.name,
                    severity: Severity::Warning,
                    text: format!(
                        "{} readings dropped ({} so far): the loop fell behind and went on \
                         from the newest",
                        s.dropped - s.dropped_told,
                        s.dropped
                    ),
                });
                s.dropped_told = s.dropped;
            }
        }
        if notice.is_some() {
            self.drops_told_at = Some(now);
        }
        notice
    }

    /// Where a driver sends its notices; they are handed on between the readings.
    pub fn notices(&self) -> Sender<Notice> {
        self.notify.clone()
    }

    /// The time of an event that is no reading, said at `now` (see the module's doc).
    fn said_at(&mut self, now: Instant) -> f64 {
        let lag = self
            .sources
            .iter()
            .map(|s| s.timeout)
            .fold(self.max_wait, Duration::max);
        let clock = now.duration_since(self.started).as_secs_f64() - lag.as_secs_f64();
        self.last_time = self.last_time.max(clock);
        self.last_time
    }

    /// The next event; `None` once every source has ended and all they sent is handed on.
    pub fn next_event(&mut self) -> Option<PlatformEvent> {
        let event = self.next();
        self.last_out = Instant::now();
        event
    }

    fn next(&mut self) -> Option<PlatformEvent> {
        loop {
            let now = Instant::now();
            for s in &mut self.sources {
                s.take(now);
            }
            if let Some(n) = self.shed(now) {
                return Some(PlatformEvent::Notice {
                    time: self.said_at(now),
                    source: n.source,
                    severity: n.severity,
                    text: n.text,
                });
            }
            if let Ok(n) = self.notices.try_recv() {
                return Some(PlatformEvent::Notice {
                    time: self.said_at(now),
                    source: n.source,
                    severity: n.severity,
                    text: n.text,
                });
            }
            // A source silent past its timeout is said once to be quiet.
            let silent = self
                .sources
                .iter()
                .position(|s| !s.quiet && s.waiting.is_empty() && now - s.last_heard > s.timeout);
            if let Some(i) = silent {
                self.sources[i].quiet = true;
                return Some(PlatformEvent::Quiet {
                    time: self.said_at(now),
                    source: self.sources[i].name,
                });
            }
            let oldest = self
                .sources
                .iter()
                .enumerate()
                .filter_map(|(i, s)| s.waiting.front().map(|e| (i, e.time())))
                .min_by(|a, b| a.1.total_cmp(&b.1));
            let Some((index, time)) = oldest else {
                if self.sources.iter().all(|s| s.ended) {
                    return None;
                }
                if self
                    .idle_after
                    .is_some_and(|idle| now - self.last_out >= idle)
                {
                    return Some(PlatformEvent::Idle {
                        time: self.said_at(now),
                    });
                }
                self.holding_since = None;
                self.wait_any(now);
                continue;
            };
            let since = *self.holding_since.get_or_insert(now);
            let everyone = !self.sources.iter().any(Source::awaited);
            if everyone || now - since >= self.max_wait {
                self.holding_since = None;
                if time < self.last_time {
                    self.late += 1;
                }
                self.last_time = self.last_time.max(time);
                let event = self.sources[index].waiting.pop_front()?;
                return Some(PlatformEvent::Sensor(event));
            }
            self.wait_awaited(since + self.max_wait);
        }
    }

    /// Waits for a reading from any source, up to the nearest timeout.
    fn wait_any(&mut self, now: Instant) {
        let until = self
            .sources
            .iter()
            .filter(|s| !s.ended && !s.quiet)
            .map(|s| s.last_heard + s.timeout)
            .chain(self.idle_after.map(|idle| self.last_out + idle))
            .min()
            .unwrap_or(now + Duration::from_millis(50))
            .max(now + Duration::from_millis(1));
        self.wait_awaited(until);
    }

    /// Waits on the sources the merger is waiting for, until `until` at most.
    fn wait_awaited(&mut self, until: Instant) {
        // Block on one awaited source for a short slice at a time, so a reading from any other
        // is seen within that slice too.
        const SLICE: Duration = Duration::from_millis(2);
        let now = Instant::now();
        let Some(source) = self.sources.iter_mut().find(|s| s.awaited()) else {
            std::thread::sleep(until.saturating_duration_since(now).min(SLICE));
            return;
        };
        let wait = until.saturating_duration_since(now).min(SLICE);
        match source.events.recv_timeout(wait) {
            Ok(e) => {
                source.waiting.push_back(e);
                source.heard(Instant::now());
            }
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => source.ended = true,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sense::Imu;

    fn imu(time: f64) -> SensorEvent {
        SensorEvent::Imu(Imu {
            time,
            roll: 0.0,
            pitch: 0.0,
            yaw_rate: 0.0,
        })
    }

    #[test]
    fn sources_at_their_own_rates_come_out_in_time_order() {
        // A wait far longer than the sources' gaps, so a loaded machine cannot break the order.
        let mut merger = Merger::new(Duration::from_secs(1));
        let fast = merger.add_source("imu", Duration::from_secs(1));
        let slow = merger.add_source("laser", Duration::from_secs(1));
        let start = Instant::now();
        let clock = move || start.elapsed().as_secs_f64();
        // The slow source's readings arrive 10 ms after they were taken (USB latency), the fast
        // one's at once: only holding the fast ones puts them in order.
        let a = std::thread::spawn(move || {
            for _ in 0..100 {
                fast.send(imu(clock())).unwrap();
                std::thread::sleep(Duration::from_millis(2));
            }
        });
        let b = std::thread::spawn(move || {
            for _ in 0..10 {
                let taken = clock();
                std::thread::sleep(Duration::from_millis(10));
                slow.send(imu(taken)).unwrap();
                std::thread::sleep(Duration::from_millis(10));
            }
        });
        let mut times = Vec::new();
        while let Some(event) = merger.next_event() {
            match event {
                PlatformEvent::Sensor(e) => times.push(e.time()),
                PlatformEvent::Quiet { source, .. } => panic!("{source} said to be quiet"),
                other => panic!("{other:?} from a merger that was not asked to say idle"),
            }
        }
        a.join().unwrap();
        b.join().unwrap();
        assert_eq!(times.len(), 110);
        assert!(times.windows(2).all(|w| w[0] <= w[1]), "{times:?}");
        assert_eq!(merger.late, 0);
    }

    #[test]
    fn a_seldom_source_holds_no_reading_back_yet_its_own_go_out_in_order() {
        // A long wait: were the camera awaited, the scan would be held for the whole second.
        let mut merger = Merger::new(Duration::from_secs(1));
        let laser = merger.add_source("laser", Duration::from_secs(5));
        let camera = merger.add_occasional_source("rgbd", Duration::from_secs(5));
        laser.send(imu(1.0)).unwrap();
        let start = Instant::now();
        let first = merger.next_event();
        assert!(
            start.elapsed() < Duration::from_millis(500),
            "held for the camera"
        );
        assert!(matches!(first, Some(PlatformEvent::Sensor(e)) if e.time() == 1.0));
        // Held with a later scan, the camera's frame goes first.
        camera.send(imu(1.5)).unwrap();
        laser.send(imu(2.0)).unwrap();
        drop((laser, camera));
        let rest: Vec<f64> = std::iter::from_fn(|| merger.next_event())
            .map(|e| e.time())
            .collect();
        assert_eq!(rest, vec![1.5, 2.0]);
    }

    #[test]
    fn a_live_source_behind_the_loop_goes_on_from_its_newest_readings_and_says_so() {
        let mut merger = Merger::new(Duration::from_millis(5));
        let laser =
            merger.add_live_source("laser", Duration::from_secs(1), Duration::from_millis(150));
        // Ten scans 0.1 s apart pile up while the loop is busy elsewhere, the last two with a
        // third in a burst beside them.
        for k in 0..10 {
            laser.send(imu(0.1 * f64::from(k))).unwrap();
        }
        laser.send(imu(0.905)).unwrap();
        drop(laser);
        let mut seen = Vec::new();
        let mut told = Vec::new();
        while let Some(event) = merger.next_event() {
            match event {
                PlatformEvent::Sensor(e) => seen.push(e.time()),
                PlatformEvent::Notice { source, text, .. } => told.push((source, text)),
                other => panic!("{other:?}"),
            }
        }
        assert_eq!(seen, vec![0.8, 0.9, 0.905]);
        assert_eq!(told.len(), 1, "{told:?}");
        assert_eq!(told[0].0, "laser");
        assert!(told[0].1.starts_with("8 readings dropped"), "{told:?}");
        assert_eq!(merger.dropped(), vec![("laser", 8)]);
    }

    #[test]
    fn with_every_source_silent_the_merger_says_idle_and_notices_in_time_order() {
        let origin = Instant::now();
        let mut merger = Merger::with_origin(Duration::from_millis(5), origin)
            .idle_after(Duration::from_millis(50));
        let laser = merger.add_source("laser", Duration::from_millis(100));
        let notify = merger.notices();
        laser.send(imu(0.001)).unwrap();
        let mut events = Vec::new();
        while origin.elapsed() < Duration::from_millis(500) {
            if events.len() == 3 {
                notify
                    .send(Notice {
                        source: "laser",
                        severity: Severity::Error,
                        text: "lost".into(),
                    })
                    .unwrap();
            }
            events.push(merger.next_event().unwrap());
        }
        assert!(matches!(events[0], PlatformEvent::Sensor(_)), "{events:?}");
        let quiet = events
            .iter()
            .filter(|e| {
                matches!(
                    e,
                    PlatformEvent::Quiet {
                        source: "laser",
                        ..
                    }
                )
            })
            .count();
        assert_eq!(quiet, 1, "{events:?}");
        let notices = events
            .iter()
            .filter(|e| matches!(e, PlatformEvent::Notice { text, .. } if text == "lost"))
            .count();
        assert_eq!(notices, 1, "{events:?}");
        let idle: Vec<f64> = events
            .iter()
            .filter_map(|e| match e {
                PlatformEvent::Idle { time } => Some(*time),
                _ => None,
            })
            .collect();
        // Every 50 ms while nothing comes (however loaded the machine, never more often).
        assert!(idle.len() >= 3, "{events:?}");
        assert!(idle.windows(2).all(|w| w[1] - w[0] >= 0.045), "{idle:?}");
        let times: Vec<f64> = events.iter().map(PlatformEvent::time).collect();
        assert!(times.windows(2).all(|w| w[0] <= w[1]), "{times:?}");
        // A reading stamped before what was said since is handed on, and counted late.
        laser.send(imu(0.002)).unwrap();
        assert!(matches!(
            merger.next_event(),
            Some(PlatformEvent::Sensor(_))
        ));
        assert_eq!(merger.late, 1);
    }

    #[test]
    fn a_silent_source_is_reported_quiet_once_and_no_longer_holds_the_rest() {
        let mut merger = Merger::new(Duration::from_millis(20));
        let imu_end = merger.add_source("imu", Duration::from_secs(5));
        let laser_end = merger.add_source("laser", Duration::from_millis(100));
        let start = Instant::now();
        let laser_thread = std::thread::spawn(move || {
            laser_end.send(imu(0.0)).unwrap();
            // Then nothing: the laser's cable is pulled, but the driver thread lives on.
            std::thread::sleep(Duration::from_millis(600));
            drop(laser_end);
        });
        let imu_thread = std::thread::spawn(move || {
            for i in 0..40 {
                imu_end.send(imu(0.01 * f64::from(i))).unwrap();
                std::thread::sleep(Duration::from_millis(10));
            }
        });
        let mut quiet = Vec::new();
        let mut readings = 0;
        let mut after_quiet = 0;
        while let Some(event) = merger.next_event() {
            match event {
                PlatformEvent::Quiet { source, .. } => quiet.push((source, start.elapsed())),
                PlatformEvent::Sensor(_) => {
                    readings += 1;
                    if !quiet.is_empty() {
                        after_quiet += 1;
                    }
                }
                other => panic!("{other:?} from a merger that was not asked to say idle"),
            }
        }
        laser_thread.join().unwrap();
        imu_thread.join().unwrap();
        assert_eq!(quiet.len(), 1, "{quiet:?}");
        assert_eq!(quiet[0].0, "laser");
        // Said after its 100 ms timeout, and before its thread ended at 600 ms: from the silence.
        assert!(quiet[0].1 >= Duration::from_millis(100), "{quiet:?}");
        assert!(quiet[0].1 < Duration::from_millis(550), "{quiet:?}");
        assert_eq!(readings, 41);
        // The IMU went on being handed on after the laser fell silent.
        assert!(after_quiet > 10, "{after_quiet}");
    }
}
