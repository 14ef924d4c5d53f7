//! Session recordings: every message each robot sent this station, as it arrived, in MCAP
//! (one channel per robot, bincode messages, zstd chunks closed every second, so a crash loses
//! at most the last second). `station --record S.mcap` writes one; `station --open S.mcap`
//! reviews it.

use proto::messages::AgentMessage;
use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::thread::JoinHandle;

/// What went wrong with a session recording.
#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    /// The file cannot be made, written or read, or is not a session.
    #[error("{path}: {reason}")]
    File {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// A message in an intact part of the file does not decode.
    #[error("{path}: message {sequence} of {topic} is malformed: {reason}")]
    Malformed {
        /// The file.
        path: PathBuf,
        /// Its sequence number.
        sequence: u32,
        /// Its channel.
        topic: String,
        /// What the decoder said.
        reason: String,
    },
}

const PROFILE: &str = "usar-station-session";
/// Channel metadata key of the robot's name.
const NAME: &str = "robot_name";

enum Item {
    Robot(usize, String),
    Message(usize, f64, Vec<u8>),
    Finish,
}

/// Writes a session on its own thread: the UI never waits for the disk.
pub struct SessionRecorder {
    tx: mpsc::SyncSender<Item>,
    thread: Option<JoinHandle<Result<(), SessionError>>>,
    path: PathBuf,
}

impl SessionRecorder {
    /// Starts a recording at `path` (replacing it).
    pub fn create(path: &Path) -> Result<Self, SessionError> {
        let error = |reason: String| SessionError::File {
            path: path.to_path_buf(),
            reason,
        };
        let file = std::fs::File::create(path).map_err(|e| error(e.to_string()))?;
        let mut writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .profile(PROFILE)
            .create(BufWriter::new(file))
            .map_err(|e| error(e.to_string()))?;
        // Bounded: a disk that falls far behind slows the UI rather than dropping messages.
        let (tx, rx) = mpsc::sync_channel::<Item>(8192);
        let owned = path.to_path_buf();
        let thread = std::thread::Builder::new()
            .name("session recorder".into())
            .spawn(move || {
                let error = |e: mcap::McapError| SessionError::File {
                    path: owned.clone(),
                    reason: e.to_string(),
                };
                let mut channels = BTreeMap::new();
                let mut sequence = 0u32;
                let mut chunk_start = f64::NEG_INFINITY;
                while let Ok(item) = rx.recv() {
                    match item {
                        Item::Robot(index, name) => {
                            let metadata = BTreeMap::from([(NAME.to_string(), name)]);
                            let id = writer
                                .add_channel(0, &format!("/robot/{index}"), "bincode", &metadata)
                                .map_err(error)?;
                            channels.insert(index, id);
                        }
                        Item::Message(index, time, bytes) => {
                            let Some(&channel_id) = channels.get(&index) else {
                                continue;
                            };
                            if time - chunk_start >= 1.0 {
                                writer.flush().map_err(error)?;
                                chunk_start = time;
                            }
                            sequence += 1;
                            let nanos = (time.max(0.0) * 1e9) as u64;
                            writer
                                .write_to_known_channel(
                                    &mcap::records::MessageHeader {
                                        channel_id,
                                        sequence,
                                        log_time: nanos,
                                        publish_time: nanos,
                                    },
                                    &bytes,
                                )
                                .map_err(error)?;
                        }
                        Item::Finish => break,
                    }
                }
                writer.finish().map_err(error)?;
                Ok(())
            })
            .map_err(|e| error(e.to_string()))?;
        Ok(Self {
            tx,
            thread: Some(thread),
            path: path.to_path_buf(),
        })
    }

    /// Names robot `index` (before its first message).
    pub fn add_robot(&self, index: usize, name: &str) {
        let _ = self.tx.send(Item::Robot(index, name.to_string()));
    }

    /// Records a message from robot `index` that arrived `time` s into the session.
    pub fn record(&self, index: usize, time: f64, message: &AgentMessage) {
        if let Ok(bytes) = proto::codec::encode(message) {
            // A recorder thread that died has said why when it is finished; the UI goes on.
            let _ = self.tx.send(Item::Message(index, time, bytes));
        }
    }

    /// Closes the recording, writing its index.
    pub fn finish(mut self) -> Result<(), SessionError> {
        self.close()
    }

    fn close(&mut self) -> Result<(), SessionError> {
        let _ = self.tx.send(Item::Finish);
        match self.thread.take() {
            Some(t) => t.join().unwrap_or_else(|_| {
                Err(SessionError::File {
                    path: self.path.clone(),
                    reason: "the recorder thread panicked".into(),
                })
            }),
            None => Ok(()),
        }
    }
}

impl Drop for SessionRecorder {
    fn drop(&mut self) {
        if let Err(e) = self.close() {
            eprintln!("session recording: {e}");
        }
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
    let file_error = |reason: String| SessionError::File {
        path: path.to_path_buf(),
        reason,
    };
    let bytes = std::fs::read(path).map_err(|e| file_error(e.to_string()))?;
    if !bytes.starts_with(mcap::MAGIC) {
        return Err(file_error(
            "not an MCAP recording (it does not start with the MCAP magic)".into(),
        ));
    }
    let options = mcap::read::Options::IgnoreEndMagic | mcap::read::Options::ValidateChunkCrcs;
    let stream = mcap::MessageStream::new_with_options(&bytes, options)
        .map_err(|e| file_error(format!("not an MCAP recording: {e}")))?;
    let mut session = Session::default();
    for message in stream {
        let message = match message {
            Ok(m) => m,
            Err(e) => {
                session.damage = Some(e.to_string());
                break;
            }
        };
        let topic = &message.channel.topic;
        let index: usize = topic
            .strip_prefix("/robot/")
            .and_then(|i| i.parse().ok())
            .filter(|&i| i < 64)
            .ok_or_else(|| {
                file_error(format!(
                    "channel {topic:?} is not a robot's: this is not a station session (an \
                     agent's recording is reviewed with `agent replay`)"
                ))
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
    }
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
        recorder.finish().unwrap();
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
            let mut w = mcap::Writer::new(BufWriter::new(file)).unwrap();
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
