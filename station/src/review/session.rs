//! Session recordings: every message each robot sent this station, as it arrived, in MCAP
//! (one channel per robot, bincode messages, zstd chunks closed every second, so a crash loses
//! at most the last second). `station --record S.mcap` writes one; `station --open S.mcap`
//! reviews it. The session is written as `.S.mcap.PID.part` beside its place and renamed to
//! `S.mcap` when the station closes it: a crash leaves the hidden one (`--open` reviews it up to
//! its last chunk), never a complete-looking `S.mcap`.

pub use agent::record::RecordingError as SessionError;
use agent::record::{ChunkedWriter, for_each_message};
use proto::messages::AgentMessage;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

const PROFILE: &str = "usar-station-session";
/// Channel metadata key of the robot's name.
const NAME: &str = "robot_name";

/// Writes a session on its own thread: the UI never waits for the disk.
pub struct SessionRecorder {
    writer: ChunkedWriter,
    path: PathBuf,
    temporary: PathBuf,
}

impl SessionRecorder {
    /// Starts a recording for `path` (replacing it once finished).
    pub fn create(path: &Path) -> Result<Self, SessionError> {
        let temporary = agent::files::temporary_name(path);
        // A disk that falls 8192 messages behind slows the UI rather than dropping messages.
        Ok(Self {
            writer: ChunkedWriter::create(&temporary, PROFILE, 8192)?,
            path: path.to_path_buf(),
            temporary,
        })
    }

    /// Names robot `index` (before its first message).
    pub fn add_robot(&self, index: usize, name: &str) {
        let metadata = BTreeMap::from([(NAME.to_string(), name.to_string())]);
        self.writer
            .add_channel(index, &format!("/robot/{index}"), metadata);
    }

    /// Records a message from robot `index` that arrived `time` s into the session.
    pub fn record(&self, index: usize, time: f64, message: &AgentMessage) {
        if let Ok(bytes) = proto::codec::encode(message) {
            self.writer.write(index, time, bytes);
        }
    }

    /// Closes the recording, writing its index, and puts it in its place.
    pub fn finish(self) -> Result<(), SessionError> {
        self.writer.finish()?;
        std::fs::rename(&self.temporary, &self.path).map_err(|e| SessionError::File {
            path: self.path.clone(),
            reason: format!(
                "cannot put the finished session in its place ({e}): it is whole in {}",
                self.temporary.display()
            ),
        })
    }
}

/// One robot's messages as recorded.
#[derive(Debug, Default)]
pub struct RecordedRobot {
    /// Its name.
    pub name: String,
    /// Its messages with their time in the session (s), in order.
    pub messages: Vec<(f64, AgentMessage)>,
}

/// A session read back.
#[derive(Debug, Default)]
pub struct Session {
    /// The robots by index.
    pub robots: Vec<RecordedRobot>,
    /// `None` if the file is whole; else what was wrong where reading stopped (everything
    /// before it is here).
    pub damage: Option<String>,
}

/// Reads a session, recovering what a crash left: every message before the first damaged
/// chunk.
pub fn read(path: &Path) -> Result<Session, SessionError> {
    let mut session = Session::default();
    session.damage = for_each_message(path, |message| {
        let topic = &message.channel.topic;
        let index: usize = topic
            .strip_prefix("/robot/")
            .and_then(|i| i.parse().ok())
            .filter(|&i| i < 64)
            .ok_or_else(|| SessionError::File {
                path: path.to_path_buf(),
                reason: format!(
                    "channel {topic:?} is not a robot's: this is not a station session (an \
                     agent's recording is reviewed with `agent replay`)"
                ),
            })?;
        let decoded: AgentMessage =
            proto::codec::decode(&message.data).map_err(|e| SessionError::Malformed {
                path: path.to_path_buf(),
                sequence: message.sequence,
                topic: topic.clone(),
                reason: e.to_string(),
            })?;
        while session.robots.len() <= index {
            session.robots.push(RecordedRobot::default());
        }
        let robot = &mut session.robots[index];
        if robot.name.is_empty() {
            robot.name = message
                .channel
                .metadata
                .get(NAME)
                .cloned()
                .unwrap_or_else(|| format!("robot {index}"));
        }
        robot
            .messages
            .push((message.log_time as f64 * 1e-9, decoded));
        Ok(())
    })?;
    Ok(session)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proto::geometry::Pose2;
    use proto::messages::PoseUpdate;

    fn pose(seq: u64) -> AgentMessage {
        AgentMessage::Pose(PoseUpdate {
            seq,
            stamp: seq as f64,
            pose: Pose2 {
                x: seq as f64,
                y: 0.0,
                theta: 0.0,
            },
            covariance: [0.0; 9],
            sent_wall_time: 0.0,
        })
    }

    #[test]
    fn a_session_reads_back_whole_and_a_cut_one_gives_what_came_before_the_cut() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.mcap");
        let recorder = SessionRecorder::create(&path).unwrap();
        recorder.add_robot(0, "alpha");
        recorder.add_robot(1, "beta");
        for i in 0..300u64 {
            recorder.record((i % 2) as usize, i as f64 * 0.05, &pose(i));
        }
        // Until it is finished, nothing is under the session's name.
        assert!(!path.exists());
        recorder.finish().unwrap();
        let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(left.len(), 1, "only the session is left: {left:?}");
        let session = read(&path).unwrap();
        assert_eq!(session.damage, None);
        assert_eq!(session.robots.len(), 2);
        assert_eq!(session.robots[1].name, "beta");
        assert_eq!(session.robots[0].messages.len(), 150);
        assert_eq!(session.robots[1].messages[2].1, pose(5));
        assert!((session.robots[1].messages[2].0 - 0.25).abs() < 1e-9);

        // A crash: the file cut two thirds of the way in.
        let bytes = std::fs::read(&path).unwrap();
        let cut = dir.path().join("cut.mcap");
        std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
        let recovered = read(&cut).unwrap();
        let got: usize = recovered.robots.iter().map(|r| r.messages.len()).sum();
        assert!(recovered.damage.is_some());
        assert!(got > 50 && got < 300, "{got} of 300 messages recovered");
        // What was recovered is exactly the start of what was written.
        for (i, (_, m)) in recovered.robots[0].messages.iter().enumerate() {
            assert_eq!(*m, pose(2 * i as u64));
        }
    }

    #[test]
    fn what_is_not_a_session_is_refused_saying_what_it_is() {
        let dir = tempfile::tempdir().unwrap();
        let text = dir.path().join("notes.mcap");
        std::fs::write(&text, "hello").unwrap();
        let e = read(&text).unwrap_err().to_string();
        assert!(e.contains("not an MCAP recording"), "{e}");
        // An MCAP file of something else: the agent's own recording has other channels.
        let other = dir.path().join("agent.mcap");
        {
            let file = std::fs::File::create(&other).unwrap();
            let mut w = mcap::Writer::new(std::io::BufWriter::new(file)).unwrap();
            let ch = w
                .add_channel(0, "/sensors", "bincode", &BTreeMap::new())
                .unwrap();
            w.write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: ch,
                    sequence: 1,
                    log_time: 0,
                    publish_time: 0,
                },
                b"xyz",
            )
            .unwrap();
            w.finish().unwrap();
        }
        let e = read(&other).unwrap_err().to_string();
        assert!(e.contains("not a station session"), "{e}");
    }
}
