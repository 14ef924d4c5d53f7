//! MCAP files as this project writes them, whatever they hold: written on their own thread in
//! zstd chunks, a chunk closed every second of the file's time so a crash loses at most that;
//! read back recovering everything before the first damaged chunk.

use super::RecordingError;
use std::collections::{BTreeMap, HashMap};
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::{Arc, mpsc};
use std::thread::JoinHandle;

enum Item {
    Channel(usize, String, BTreeMap<String, String>),
    Message(usize, f64, Vec<u8>),
    Finish,
}

/// Seconds of the file's time per chunk.
const CHUNK_SECONDS: f64 = 1.0;

/// An MCAP file being written on its own thread.
pub struct ChunkedWriter {
    tx: mpsc::SyncSender<Item>,
    thread: Option<JoinHandle<Result<(), RecordingError>>>,
    path: PathBuf,
}

impl ChunkedWriter {
    /// Starts writing `path` (replacing it) with this MCAP profile. At most `backlog` messages
    /// wait for the disk: beyond, the writer's callers wait, rather than lose messages.
    pub fn create(path: &Path, profile: &str, backlog: usize) -> Result<Self, RecordingError> {
        let file_error = |reason: String| RecordingError::File {
            path: path.to_path_buf(),
            reason,
        };
        let file = std::fs::File::create(path).map_err(|e| file_error(e.to_string()))?;
        let mut writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .profile(profile)
            .create(BufWriter::new(file))
            .map_err(|e| file_error(e.to_string()))?;
        let (tx, rx) = mpsc::sync_channel::<Item>(backlog);
        let owned = path.to_path_buf();
        let thread = std::thread::Builder::new()
            .name("mcap writer".into())
            .spawn(move || {
                let error = |e: mcap::McapError| RecordingError::File {
                    path: owned.clone(),
                    reason: e.to_string(),
                };
                let mut channels = BTreeMap::new();
                let mut sequence = 0u32;
                let mut chunk_start = f64::NEG_INFINITY;
                while let Ok(item) = rx.recv() {
                    match item {
                        Item::Channel(key, topic, metadata) => {
                            let id = writer
                                .add_channel(0, &topic, "bincode", &metadata)
                                .map_err(error)?;
                            channels.insert(key, id);
                        }
                        Item::Message(key, time, bytes) => {
                            let Some(&channel_id) = channels.get(&key) else {
                                continue;
                            };
                            if time - chunk_start >= CHUNK_SECONDS {
                                // Close the chunk: what is written survives a crash from here.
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
            .map_err(|e| file_error(e.to_string()))?;
        Ok(Self {
            tx,
            thread: Some(thread),
            path: path.to_path_buf(),
        })
    }

    /// Adds a channel of bincode messages, known to [`Self::write`] as `key`.
    pub fn add_channel(&self, key: usize, topic: &str, metadata: BTreeMap<String, String>) {
        let _ = self
            .tx
            .send(Item::Channel(key, topic.to_string(), metadata));
    }

    /// Writes a message on channel `key` at `time` (s, the file's time).
    pub fn write(&self, key: usize, time: f64, bytes: Vec<u8>) {
        // A writer thread that died says why when finished; its callers go on.
        let _ = self.tx.send(Item::Message(key, time, bytes));
    }

    /// Closes the file, writing its index.
    pub fn finish(mut self) -> Result<(), RecordingError> {
        self.close()
    }

    fn close(&mut self) -> Result<(), RecordingError> {
        let _ = self.tx.send(Item::Finish);
        match self.thread.take() {
            Some(t) => t.join().unwrap_or_else(|_| {
                Err(RecordingError::File {
                    path: self.path.clone(),
                    reason: "the writer thread panicked".into(),
                })
            }),
            None => Ok(()),
        }
    }
}

impl Drop for ChunkedWriter {
    fn drop(&mut self) {
        if let Err(e) = self.close() {
            eprintln!("recording: {e}");
        }
    }
}

/// Hands each message of an MCAP file to `take`, in the order written, one chunk decompressed
/// at a time. Stops at the first damaged chunk and says so in the result's second part (`None`:
/// the file is whole); an error from `take` stops the reading and is returned.
pub fn for_each_message(
    path: &Path,
    mut take: impl FnMut(&mcap::Message<'_>) -> Result<(), RecordingError>,
) -> Result<Option<String>, RecordingError> {
    let bytes = std::fs::read(path).map_err(|e| RecordingError::File {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    if !bytes.starts_with(mcap::MAGIC) {
        return Err(RecordingError::File {
            path: path.to_path_buf(),
            reason: "not an MCAP recording (it does not start with the MCAP magic)".into(),
        });
    }
    // A crashed writer leaves no end magic; a chunk whose CRC fails is where damage starts.
    let mut records = Records::new(&bytes, true, true);
    let mut channels: HashMap<u16, Arc<mcap::Channel<'static>>> = HashMap::new();
    while let Some(record) = next_guarded(&mut records) {
        let record = match record {
            Ok(Ok(record)) => record,
            Ok(Err(e)) => return Ok(Some(e.to_string())),
            Err(()) => return Ok(Some("a record runs past the end of the file".into())),
        };
        match record {
            mcap::records::Record::Channel(c) => {
                let channel = mcap::Channel {
                    id: c.id,
                    topic: c.topic,
                    schema: None,
                    message_encoding: c.message_encoding,
                    metadata: c.metadata,
                };
                channels.insert(c.id, Arc::new(channel));
            }
            mcap::records::Record::Message { header, data } => {
                let Some(channel) = channels.get(&header.channel_id) else {
                    return Ok(Some(format!(
                        "a message on channel {} before that channel's record",
                        header.channel_id
                    )));
                };
                take(&mcap::Message {
                    channel: Arc::clone(channel),
                    sequence: header.sequence,
                    log_time: header.log_time,
                    publish_time: header.publish_time,
                    data,
                })?;
            }
            mcap::records::Record::DataEnd(_) => break,
            _ => {}
        }
    }
    Ok(None)
}

/// The most bytes one MCAP record may claim, within a chunk too: far above any message we or a
/// ROS 2 bag write (a 4K depth image is 16 MB), far below what would exhaust memory. The mcap
/// crate's readers that unpack chunks take any length, and overflow on some (found by fuzzing,
/// `agent/fuzz/regressions/`); past this a length is an error, never an allocation.
pub(crate) const RECORD_LIMIT: usize = 256 << 20;

/// The records of an MCAP file in order, chunks' records unpacked, every length held to
/// [`RECORD_LIMIT`]. After the first error it yields no more.
pub(crate) struct Records<'a> {
    rest: &'a [u8],
    reader: mcap::sans_io::LinearReader,
    failed: bool,
}

impl<'a> Records<'a> {
    /// Reads `bytes` (a whole file, magic and all); `ignore_end_magic` for a file a crash may
    /// have cut short, `validate_crcs` to find damage inside chunks.
    pub(crate) fn new(bytes: &'a [u8], ignore_end_magic: bool, validate_crcs: bool) -> Self {
        let options = mcap::sans_io::LinearReaderOptions::default()
            .with_record_length_limit(RECORD_LIMIT)
            .with_skip_end_magic(ignore_end_magic)
            .with_validate_chunk_crcs(validate_crcs);
        Self {
            rest: bytes,
            reader: mcap::sans_io::LinearReader::new_with_options(options),
            failed: false,
        }
    }
}

impl Iterator for Records<'_> {
    type Item = Result<mcap::records::Record<'static>, mcap::McapError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.failed {
            return None;
        }
        while let Some(event) = self.reader.next_event() {
            let item = match event {
                Ok(mcap::sans_io::LinearReadEvent::ReadRequest(need)) => {
                    let n = need.min(self.rest.len());
                    self.reader.insert(n).copy_from_slice(&self.rest[..n]);
                    self.reader.notify_read(n);
                    self.rest = &self.rest[n..];
                    continue;
                }
                Ok(mcap::sans_io::LinearReadEvent::Record { data, opcode }) => {
                    mcap::parse_record(opcode, data).map(|r| r.into_owned())
                }
                Err(e) => Err(e),
            };
            self.failed = item.is_err();
            return Some(item);
        }
        None
    }
}

/// The next item of an MCAP reader, a panic of the reader's own taken as the end of what can be
/// read (`Some(Err(()))`): the mcap crate overflows on some hostile record lengths (found by
/// fuzzing, `agent/fuzz/regressions/recording/`), and bad input must never bring the robot down.
pub(crate) fn next_guarded<I: Iterator>(items: &mut I) -> Option<Result<I::Item, ()>> {
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| items.next())) {
        Ok(item) => item.map(Ok),
        Err(_) => Some(Err(())),
    }
}
