//! The review's timeline: each robot's mirror as it was at any moment of a session. Snapshots
//! of the mirror every few seconds index the messages, so a seek is a snapshot's clone (cheap:
//! tiles and keyframes are shared) plus at most a few seconds of messages.

use super::session::Session;
use crate::state::Mirror;
use proto::messages::AgentMessage;

/// Seconds of session between snapshots.
pub const SNAPSHOT_PERIOD: f64 = 5.0;

/// The bytes each message counts for in the review's link figures: none.
const NO_BYTES: usize = 0;

struct RobotTimeline {
    name: String,
    messages: Vec<(f64, AgentMessage)>,
    /// (time, index of the first message after it, mirror with every message before it).
    snapshots: Vec<(f64, usize, Mirror)>,
}

fn take(mirror: &mut Mirror, message: &AgentMessage) {
    mirror.apply(message.clone(), NO_BYTES, 0.0);
    // Latencies mean nothing in review, and would make every snapshot grow.
    mirror.stats.pose_latency.clear();
}

impl RobotTimeline {
    fn new(name: String, messages: Vec<(f64, AgentMessage)>, start: f64) -> Self {
        let mut snapshots = vec![(start, 0, Mirror::default())];
        let mut mirror = Mirror::default();
        let mut next_snapshot = start + SNAPSHOT_PERIOD;
        for (i, (time, message)) in messages.iter().enumerate() {
            while *time >= next_snapshot {
                snapshots.push((next_snapshot, i, mirror.clone()));
                next_snapshot += SNAPSHOT_PERIOD;
            }
            take(&mut mirror, message);
        }
        Self {
            name,
            messages,
            snapshots,
        }
    }

    /// The mirror with every message up to and including `time`, and the index of the next.
    fn seek(&self, time: f64) -> (Mirror, usize) {
        let s = self
            .snapshots
            .partition_point(|(t, _, _)| *t <= time)
            .saturating_sub(1);
        let (_, first, snapshot) = &self.snapshots[s];
        let (mut mirror, mut next) = (snapshot.clone(), *first);
        while let Some((t, message)) = self.messages.get(next)
            && *t <= time
        {
            take(&mut mirror, message);
            next += 1;
        }
        (mirror, next)
    }
}

/// Each robot's state through a session.
pub struct Timeline {
    robots: Vec<RobotTimeline>,
    start: f64,
    end: f64,
    /// What was wrong with the file where reading stopped, if anything.
    pub damage: Option<String>,
}

/// Where a review stands for one robot: the next message to take.
#[derive(Clone, Copy, Debug, Default)]
pub struct Cursor {
    next: usize,
    time: f64,
}

impl Timeline {
    /// Indexes a session.
    pub fn new(session: Session) -> Self {
        let times = session
            .robots
            .iter()
            .flat_map(|r| r.messages.first().into_iter().chain(r.messages.last()))
            .map(|(t, _)| *t);
        let (start, end) = times.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), t| {
            (a.min(t), b.max(t))
        });
        let (start, end) = if start.is_finite() {
            (start, end)
        } else {
            (0.0, 0.0)
        };
        Self {
            robots: session
                .robots
                .into_iter()
                .map(|r| RobotTimeline::new(r.name, r.messages, start))
                .collect(),
            start,
            end,
            damage: session.damage,
        }
    }

    /// The session's first and last message times (s).
    pub fn span(&self) -> (f64, f64) {
        (self.start, self.end)
    }

    /// The robots' names, by index.
    pub fn names(&self) -> Vec<String> {
        self.robots.iter().map(|r| r.name.clone()).collect()
    }

    /// Every keyframe robot `robot` sent in the session, as first sent.
    pub fn keyframes(&self, robot: usize) -> Vec<std::sync::Arc<proto::keyframe::Keyframe>> {
        self.robots[robot]
            .messages
            .iter()
            .filter_map(|(_, m)| match m {
                AgentMessage::Keyframe(k) => Some(std::sync::Arc::new((**k).clone())),
                _ => None,
            })
            .collect()
    }

    /// Snapshots held, over all robots.
    pub fn snapshots(&self) -> usize {
        self.robots.iter().map(|r| r.snapshots.len()).sum()
    }

    /// Robot `robot`'s mirror at `time`, with the cursor there.
    pub fn seek(&self, robot: usize, time: f64) -> (Mirror, Cursor) {
        let (mirror, next) = self.robots[robot].seek(time);
        (mirror, Cursor { next, time })
    }

    /// Brings `mirror` at `cursor` to `time`: forward a little, by taking the messages between;
    /// otherwise by seeking.
    pub fn advance(&self, robot: usize, mirror: &mut Mirror, cursor: &mut Cursor, time: f64) {
        let r = &self.robots[robot];
        if time < cursor.time || time - cursor.time > SNAPSHOT_PERIOD {
            (*mirror, *cursor) = self.seek(robot, time);
            return;
        }
        while let Some((t, message)) = r.messages.get(cursor.next)
            && *t <= time
        {
            take(mirror, message);
            cursor.next += 1;
        }
        cursor.time = time;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::review::session::RecordedRobot;
    use proto::geometry::Pose2;
    use proto::messages::PoseUpdate;

    fn pose(seq: u64, x: f64) -> AgentMessage {
        AgentMessage::Pose(PoseUpdate {
            seq,
            stamp: seq as f64,
            pose: Pose2 {
                x,
                y: 0.0,
                theta: 0.0,
            },
            covariance: [0.0; 9],
            sent_wall_time: 0.0,
        })
    }

    #[test]
    fn a_seek_anywhere_gives_the_state_of_that_moment_and_playing_on_agrees_with_it() {
        // 60 s of poses at 10 Hz, x = time.
        let messages: Vec<(f64, AgentMessage)> = (0..600)
            .map(|i| (f64::from(i) * 0.1, pose(i as u64, f64::from(i) * 0.1)))
            .collect();
        let session = Session {
            robots: vec![RecordedRobot {
                name: "r".into(),
                messages,
            }],
            damage: None,
        };
        let timeline = Timeline::new(session);
        assert_eq!(timeline.span(), (0.0, 59.900000000000006));
        assert_eq!(timeline.snapshots(), 12);
        for t in [0.0, 4.95, 5.0, 17.33, 59.9] {
            let (mirror, _) = timeline.seek(0, t);
            let x = mirror.pose.unwrap().pose.x;
            assert!(x <= t + 1e-9 && t - x < 0.1 + 1e-9, "at {t}: x {x}");
        }
        // Backwards, then playing forward in small steps and a jump: always the same state as
        // a seek.
        let (mut mirror, mut cursor) = timeline.seek(0, 40.0);
        for t in [12.0, 12.05, 12.3, 16.0, 30.0, 29.0] {
            timeline.advance(0, &mut mirror, &mut cursor, t);
            let (expected, _) = timeline.seek(0, t);
            assert_eq!(mirror.pose, expected.pose, "at {t}");
            assert_eq!(mirror.path.len(), expected.path.len(), "at {t}");
        }
    }
}
