//! Teleop scripts: `"0.3 0.0 5s; 0 0.5 2s; scan 4s; estop 1s"` drives 0.3 m/s straight for 5 s,
//! turns at 0.5 rad/s for 2 s, then asks for a keyframe ("scan here") and waits 4 s standing,
//! then presses the e-stop and waits 1 s (what follows tries to drive a latched robot).

use std::fmt;

/// One segment: a velocity held for a time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Segment {
    /// Forward speed (m/s).
    pub linear: f64,
    /// Turn rate (rad/s).
    pub angular: f64,
    /// How long (s).
    pub duration: f64,
    /// Ask "scan here" as the segment starts (then stand for its duration).
    pub scan_here: bool,
    /// Press the e-stop as the segment starts (then stand for its duration).
    pub estop: bool,
}

/// A script that does not parse, with the segment and what is wrong.
#[derive(Clone, Debug, PartialEq)]
pub struct ScriptError {
    /// Segment number (1-based).
    pub segment: usize,
    /// The segment's text.
    pub text: String,
    /// What is wrong.
    pub reason: &'static str,
}

impl fmt::Display for ScriptError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "teleop script, segment {} ({:?}): {}; expected \"LINEAR ANGULAR DURATIONs\", \"scan [DURATIONs]\" or \"estop [DURATIONs]\", e.g. \"0.3 0.0 5s; scan 3s\"",
            self.segment, self.text, self.reason
        )
    }
}

impl std::error::Error for ScriptError {}

/// How long a `scan` segment stands by default (s): braking, the frame, and a margin.
const SCAN_STAND: f64 = 3.0;

/// How long an `estop` segment stands by default (s).
const ESTOP_STAND: f64 = 1.0;

/// Parses a script: segments separated by `;`, each `linear angular duration`,
/// `scan [duration]` or `estop [duration]`, with durations in seconds, `s` optional.
pub fn parse(text: &str) -> Result<Vec<Segment>, ScriptError> {
    let mut segments = Vec::new();
    for (i, part) in text.split(';').enumerate() {
        let part = part.trim();
        if part.is_empty() {
            continue;
        }
        let error = |reason| ScriptError {
            segment: i + 1,
            text: part.to_string(),
            reason,
        };
        let fields: Vec<&str> = part.split_whitespace().collect();
        let seconds = |s: &str| {
            s.trim_end_matches('s')
                .parse::<f64>()
                .ok()
                .filter(|d| d.is_finite() && *d >= 0.0)
                .ok_or_else(|| error("the duration is not a number of seconds"))
        };
        let standing = match fields.first() {
            Some(&"scan") => Some((true, SCAN_STAND, "scan takes at most a duration")),
            Some(&"estop") => Some((false, ESTOP_STAND, "estop takes at most a duration")),
            _ => None,
        };
        if let Some((scan_here, stand, too_many)) = standing {
            let duration = match fields[1..] {
                [] => stand,
                [d] => seconds(d)?,
                _ => return Err(error(too_many)),
            };
            segments.push(Segment {
                linear: 0.0,
                angular: 0.0,
                duration,
                scan_here,
                estop: !scan_here,
            });
            continue;
        }
        let [linear, angular, duration] = fields[..] else {
            return Err(error("needs three fields"));
        };
        let number = |s: &str| s.parse::<f64>().ok().filter(|v| v.is_finite());
        let linear = number(linear).ok_or_else(|| error("the speed is not a number"))?;
        let angular = number(angular).ok_or_else(|| error("the turn rate is not a number"))?;
        let duration = seconds(duration)?;
        segments.push(Segment {
            linear,
            angular,
            duration,
            scan_here: false,
            estop: false,
        });
    }
    Ok(segments)
}

/// The segment (number and segment) a script is in at `t` seconds from its start, `None` once
/// it has ended.
pub fn at(segments: &[Segment], t: f64) -> Option<(usize, Segment)> {
    let mut start = 0.0;
    for (i, s) in segments.iter().enumerate() {
        if t < start + s.duration {
            return Some((i, *s));
        }
        start += s.duration;
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scripts_parse_and_bad_ones_say_which_segment() {
        let s = parse("0.3 0.0 5s; 0 0.5 2; scan; scan 1s; estop; 0.3 0 1").unwrap();
        assert_eq!(s.len(), 6);
        assert!(s[4].estop && !s[4].scan_here && s[4].duration == 1.0);
        assert!(!s[5].estop && !s[2].estop);
        assert!(parse("estop 1 2").is_err());
        let velocity = |t| at(&s, t).map(|(_, g)| (g.linear, g.angular));
        assert_eq!(velocity(4.9), Some((0.3, 0.0)));
        assert_eq!(velocity(6.0), Some((0.0, 0.5)));
        let (i, scan) = at(&s, 7.1).unwrap();
        assert_eq!((i, scan.scan_here, scan.duration), (2, true, 3.0));
        assert_eq!(at(&s, 10.5).unwrap().0, 3);
        assert_eq!(at(&s, 11.1).unwrap().0, 4);
        assert_eq!(at(&s, 13.1), None);
        assert!(parse("scan 2 3").is_err());
        assert!(parse("scan soon").is_err());
        let e = parse("0.3 0 1s; fast 0 2s").unwrap_err();
        assert_eq!(e.segment, 2);
        assert!(e.to_string().contains("speed is not a number"), "{e}");
        assert!(parse("0.3 0").is_err());
        assert!(parse("0.3 0 -1s").is_err());
    }
}
