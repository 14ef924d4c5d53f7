//! What the operator must be told is out of date. Over a bad radio the map, the pose and the
//! robot's own word arrive late or stop while the window still shows the last of them; a
//! robot drawn where it was two seconds ago looks like a robot standing there. A pure function
//! of when each stream was last heard and the time now.

/// When each stream was last heard (s since the UNIX epoch, by the station's clock).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Heard {
    /// Anything at all.
    pub any: Option<f64>,
    /// A pose newer than the one held.
    pub pose: Option<f64>,
    /// The agent's word that a map round is complete (its hash, after the tiles).
    pub map: Option<f64>,
    /// Telemetry (what the motors were given, the safety layer's stop).
    pub telemetry: Option<f64>,
}

/// A stream the station follows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stream {
    /// The link as a whole: nothing heard at all.
    Link,
    /// The robot's pose.
    Pose,
    /// The map.
    Map,
    /// The robot's telemetry.
    Telemetry,
}

/// How far out of date.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Severity {
    /// Later than it should be: take it with care.
    Late,
    /// So late that it says nothing of now.
    Lost,
}

/// A stream out of date.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stale {
    /// Which.
    pub stream: Stream,
    /// Seconds since it was last heard.
    pub age_s: f64,
    /// How far out of date.
    pub severity: Severity,
}

/// Late and lost ages (s) per stream, from the agent's rates: poses come with every scan (10 to
/// 40 Hz), telemetry at 5 Hz, a map round every second; late is several periods missed, so one
/// lost datagram or a jittery radio does not raise it.
const fn limits(stream: Stream) -> (f64, f64) {
    match stream {
        Stream::Link => (1.0, 5.0),
        Stream::Pose => (0.5, 2.0),
        Stream::Map => (3.0, 10.0),
        Stream::Telemetry => (2.0, 5.0),
    }
}

/// Every stream out of date at `now`, worst first. A stream never heard is not stale (there is
/// nothing shown to mistrust); before anything is heard nothing is.
pub fn assess(heard: &Heard, now: f64) -> Vec<Stale> {
    let mut stale: Vec<Stale> = [
        (Stream::Link, heard.any),
        (Stream::Pose, heard.pose),
        (Stream::Map, heard.map),
        (Stream::Telemetry, heard.telemetry),
    ]
    .into_iter()
    .filter_map(|(stream, at)| {
        let age_s = (now - at?).max(0.0);
        let (late, lost) = limits(stream);
        let severity = if age_s >= lost {
            Severity::Lost
        } else if age_s >= late {
            Severity::Late
        } else {
            return None;
        };
        Some(Stale {
            stream,
            age_s,
            severity,
        })
    })
    .collect();
    stale.sort_by_key(|s| std::cmp::Reverse(s.severity));
    stale
}

/// An age in words: tenths under 10 s, seconds under two minutes, then minutes.
pub fn age_words(age_s: f64) -> String {
    if age_s < 10.0 {
        format!("{age_s:.1} s")
    } else if age_s < 120.0 {
        format!("{age_s:.0} s")
    } else {
        format!("{:.0} min", age_s / 60.0)
    }
}

impl Stale {
    /// In words, for the operator.
    pub fn words(&self) -> String {
        let age = age_words(self.age_s);
        match self.stream {
            Stream::Link => format!("nothing heard for {age}"),
            Stream::Pose => format!("pose {age} old"),
            Stream::Map => format!("map {age} behind"),
            Stream::Telemetry => format!("telemetry {age} old"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fresh_streams_and_unheard_ones_are_not_stale() {
        let heard = Heard {
            any: Some(100.0),
            pose: Some(99.9),
            map: Some(98.0),
            telemetry: None,
        };
        assert!(assess(&heard, 100.2).is_empty());
        assert!(assess(&Heard::default(), 1e9).is_empty());
    }

    #[test]
    fn a_silent_radio_makes_each_stream_late_then_lost_worst_first() {
        let heard = Heard {
            any: Some(100.0),
            pose: Some(100.0),
            map: Some(99.5),
            telemetry: Some(99.9),
        };
        let at = |now| assess(&heard, now);
        let streams = |now| at(now).iter().map(|s| s.stream).collect::<Vec<_>>();
        assert_eq!(streams(100.6), vec![Stream::Pose]);
        assert_eq!(at(100.6)[0].severity, Severity::Late);
        assert_eq!(streams(101.2), vec![Stream::Link, Stream::Pose]);
        // Pose lost (2 s), the rest late.
        let s = at(102.5);
        assert_eq!(s[0].stream, Stream::Pose);
        assert_eq!(s[0].severity, Severity::Lost);
        assert!(s[1..].iter().all(|s| s.severity == Severity::Late));
        assert_eq!(s.len(), 4);
        assert!(at(200.0).iter().all(|s| s.severity == Severity::Lost));
        assert_eq!(at(102.5)[0].words(), "pose 2.5 s old");
    }

    #[test]
    fn ages_read_as_an_operator_would_say_them() {
        assert_eq!(age_words(0.54), "0.5 s");
        assert_eq!(age_words(42.4), "42 s");
        assert_eq!(age_words(600.0), "10 min");
    }
}
