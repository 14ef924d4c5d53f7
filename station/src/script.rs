//! Teleop scripts: `"0.3 0.0 5s; 0 0.5 2s"` drives 0.3 m/s straight for 5 s, then turns at
//! 0.5 rad/s for 2 s.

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
            "teleop script, segment {} ({:?}): {}; expected \"LINEAR ANGULAR DURATIONs\", e.g. \"0.3 0.0 5s\"",
            self.segment, self.text, self.reason
        )
    }
}

impl std::error::Error for ScriptError {}

/// Parses a script: segments separated by `;`, each `linear angular duration` with the duration
/// in seconds, `s` optional.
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
        let [linear, angular, duration] = fields[..] else {
            return Err(error("needs three fields"));
        };
        let number = |s: &str| s.parse::<f64>().ok().filter(|v| v.is_finite());
        let linear = number(linear).ok_or_else(|| error("the speed is not a number"))?;
        let angular = number(angular).ok_or_else(|| error("the turn rate is not a number"))?;
        let duration = number(duration.trim_end_matches('s'))
            .filter(|d| *d >= 0.0)
            .ok_or_else(|| error("the duration is not a number of seconds"))?;
        segments.push(Segment {
            linear,
            angular,
            duration,
        });
    }
    Ok(segments)
}

/// The velocity a script asks at `t` seconds from its start, `None` once it has ended.
pub fn at(segments: &[Segment], t: f64) -> Option<(f64, f64)> {
    let mut start = 0.0;
    for s in segments {
        if t < start + s.duration {
            return Some((s.linear, s.angular));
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
        let s = parse("0.3 0.0 5s; 0 0.5 2").unwrap();
        assert_eq!(s.len(), 2);
        assert_eq!(at(&s, 4.9), Some((0.3, 0.0)));
        assert_eq!(at(&s, 6.0), Some((0.0, 0.5)));
        assert_eq!(at(&s, 7.1), None);
        let e = parse("0.3 0 1s; fast 0 2s").unwrap_err();
        assert_eq!(e.segment, 2);
        assert!(e.to_string().contains("speed is not a number"), "{e}");
        assert!(parse("0.3 0").is_err());
        assert!(parse("0.3 0 -1s").is_err());
    }
}
