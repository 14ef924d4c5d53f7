//! MCAP files as this project writes them, whatever they hold: written on their own thread in
//! zstd chunks, a chunk closed every second of the file's time so a crash loses at most that;
//! read back recovering everything before the first damaged chunk.

use super::RecordingError;
use std::collections::{BTreeMap, HashMap};
use std::io::{BufWriter, Seek, Write};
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
        let file = std::fs::File::create(path).map_err(|e| RecordingError::File {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
        Self::start(BufWriter::new(file), path, profile, backlog)
    }

    /// Starts writing onto `out`, which is `path`.
    fn start<W: Write + Seek + Send + 'static>(
        out: W,
        path: &Path,
        profile: &str,
        backlog: usize,
    ) -> Result<Self, RecordingError> {
        let file_error = |reason: String| RecordingError::File {
            path: path.to_path_buf(),
            reason,
        };
        let mut writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .profile(profile)
            .create(out)
            .map_err(|e| file_error(e.to_string()))?;
        let (tx, rx) = mpsc::sync_channel::<Item>(backlog);
        let owned = path.to_path_buf();
        let thread = std::thread::Builder::new()
            .name("mcap writer".into())
            .spawn(move || {
                let result = write_items(&mut writer, &rx);
                let result = result.and_then(|()| writer.finish().map(drop));
                result.map_err(|e| {
                    let error = RecordingError::File {
                        path: owned.clone(),
                        reason: explain(&e),
                    };
                    // Said now, not only at the end: the operator may free space or stop.
                    eprintln!("recording stopped: {error}");
                    error
                })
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

/// Writes what comes until told to finish (or every sender is gone), a chunk closed every
/// [`CHUNK_SECONDS`] of the file's time.
fn write_items<W: Write + Seek>(
    writer: &mut mcap::Writer<W>,
    rx: &mpsc::Receiver<Item>,
) -> Result<(), mcap::McapError> {
    let mut channels = BTreeMap::new();
    let mut sequence = 0u32;
    let mut chunk_start = f64::NEG_INFINITY;
    while let Ok(item) = rx.recv() {
        match item {
            Item::Channel(key, topic, metadata) => {
                let id = writer.add_channel(0, &topic, "bincode", &metadata)?;
                channels.insert(key, id);
            }
            Item::Message(key, time, bytes) => {
                let Some(&channel_id) = channels.get(&key) else {
                    continue;
                };
                if time - chunk_start >= CHUNK_SECONDS {
                    // Close the chunk: what is written survives a crash from here.
                    writer.flush()?;
                    chunk_start = time;
                }
                sequence += 1;
                let nanos = (time.max(0.0) * 1e9) as u64;
                writer.write_to_known_channel(
                    &mcap::records::MessageHeader {
                        channel_id,
                        sequence,
                        log_time: nanos,
                        publish_time: nanos,
                    },
                    &bytes,
                )?;
            }
            Item::Finish => break,
        }
    }
    Ok(())
}

/// A writer's error in words: a full disk said as one, with what it leaves.
fn explain(e: &mcap::McapError) -> String {
    match e {
        mcap::McapError::Io(io) if io.kind() == std::io::ErrorKind::StorageFull => format!(
            "the disk is full ({io}); the chunks written before it are kept (`agent replay` \
             recovers them)"
        ),
        e => e.to_string(),
    }
}

/// Hands each message of an MCAP file to `take`, in the order written, the file read one record
/// at a time (a recording of hours is never in memory whole). Stops at the first damaged chunk and says so in the result's second part (`None`:
/// the file is whole); an error from `take` stops the reading and is returned.
pub fn for_each_message(
    path: &Path,
    mut take: impl FnMut(&mcap::Message<'_>) -> Result<(), RecordingError>,
) -> Result<Option<String>, RecordingError> {
    let file_error = |e: std::io::Error| RecordingError::File {
        path: path.to_path_buf(),
        reason: e.to_string(),
    };
    let mut file = std::fs::File::open(path).map_err(file_error)?;
    let mut magic = [0u8; 8];
    let starts_right = match std::io::Read::read_exact(&mut file, &mut magic) {
        Ok(()) => &magic[..] == mcap::MAGIC,
        Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => false,
        Err(e) => return Err(file_error(e)),
    };
    if !starts_right {
        return Err(RecordingError::File {
            path: path.to_path_buf(),
            reason: "not an MCAP recording (it does not start with the MCAP magic)".into(),
        });
    }
    file.seek(std::io::SeekFrom::Start(0)).map_err(file_error)?;
    // A crashed writer leaves no end magic; a chunk whose CRC fails is where damage starts.
    let size = file.metadata().map_err(file_error)?.len();
    let mut records = Records::new(std::io::BufReader::new(file), size, true, true);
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

/// A record (a chunk unpacked included) claims at most this many times the bytes of its whole
/// file: sensor data compresses 2–5 times, so a 50-byte file claiming a 256 MB chunk is
/// hostile, and is refused before the reader makes room for it.
const RECORD_PER_FILE_BYTE: u64 = 64;

/// The record length limit for a file of `size` bytes.
fn record_limit(size: u64) -> usize {
    let limit = size.saturating_mul(RECORD_PER_FILE_BYTE).max(1 << 20);
    usize::try_from(limit)
        .unwrap_or(usize::MAX)
        .min(RECORD_LIMIT)
}

/// The records of an MCAP file in order, chunks' records unpacked, every length held to
/// [`RECORD_LIMIT`]; read from `source` as they are needed. After the first error it yields no
/// more.
pub(crate) struct Records<R> {
    source: R,
    reader: mcap::sans_io::LinearReader,
    failed: bool,
}

impl<R: std::io::Read> Records<R> {
    /// Reads `source` (a whole file of `size` bytes, magic and all); `ignore_end_magic` for a
    /// file a crash may have cut short, `validate_crcs` to find damage inside chunks.
    pub(crate) fn new(source: R, size: u64, ignore_end_magic: bool, validate_crcs: bool) -> Self {
        let options = mcap::sans_io::LinearReaderOptions::default()
            .with_record_length_limit(record_limit(size))
            .with_skip_end_magic(ignore_end_magic)
            .with_validate_chunk_crcs(validate_crcs);
        Self {
            source,
            reader: mcap::sans_io::LinearReader::new_with_options(options),
            failed: false,
        }
    }
}

impl<R: std::io::Read> Iterator for Records<R> {
    type Item = Result<mcap::records::Record<'static>, mcap::McapError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.failed {
            return None;
        }
        while let Some(event) = self.reader.next_event() {
            let item = match event {
                Ok(mcap::sans_io::LinearReadEvent::ReadRequest(need)) => {
                    // Nothing read is the end of the file, as the reader takes it.
                    match read_some(&mut self.source, self.reader.insert(need)) {
                        Ok(n) => {
                            self.reader.notify_read(n);
                            continue;
                        }
                        Err(e) => Err(mcap::McapError::Io(e)),
                    }
                }
                Ok(mcap::sans_io::LinearReadEvent::Record { data, opcode }) => {
                    if !WANTED.contains(&opcode) {
                        continue;
                    }
                    match lengths_fit(opcode, data) {
                        Ok(()) => mcap::parse_record(opcode, data).map(|r| r.into_owned()),
                        Err(len) => Err(mcap::McapError::RecordTooLarge { opcode, len }),
                    }
                }
                Err(e) => Err(e),
            };
            self.failed = item.is_err();
            return Some(item);
        }
        None
    }
}

/// The records the readers use (schema, channel, message, data end); the others (header, indexes,
/// statistics, attachments, metadata) are passed over unparsed.
const WANTED: [u8; 4] = [0x03, 0x04, 0x05, 0x0F];

/// Whether every length inside a record (its strings, byte fields and maps) fits in the record;
/// else the length claimed. The mcap crate reserves a claimed length before reading it, so a
/// 37-byte record claiming a 4 GB string would have it allocate 4 GB (found by fuzzing).
fn lengths_fit(opcode: u8, data: &[u8]) -> Result<(), u64> {
    /// Takes a u32 length and that many bytes off `rest`.
    fn field(rest: &mut &[u8]) -> Result<(), u64> {
        let bytes: [u8; 4] = rest.get(..4).and_then(|b| b.try_into().ok()).ok_or(4u64)?;
        let n = u32::from_le_bytes(bytes);
        *rest = rest[4..].get(n as usize..).ok_or(u64::from(n))?;
        Ok(())
    }
    let fixed = |n: usize| data.get(n..).ok_or(n as u64);
    match opcode {
        // Schema: id, name, encoding, data.
        0x03 => {
            let mut rest = fixed(2)?;
            (0..3).try_for_each(|_| field(&mut rest))
        }
        // Channel: id, schema id, topic, message encoding, metadata (strings in a map).
        0x04 => {
            let mut rest = fixed(4)?;
            field(&mut rest)?;
            field(&mut rest)?;
            let map_start = rest;
            field(&mut rest)?;
            let mut map = &map_start[4..map_start.len() - rest.len()];
            while !map.is_empty() {
                field(&mut map)?;
                field(&mut map)?;
            }
            Ok(())
        }
        _ => Ok(()),
    }
}

/// Reads into `buf` what `source` has (at least a byte unless at its end), riding out
/// interruptions.
fn read_some(source: &mut impl std::io::Read, buf: &mut [u8]) -> std::io::Result<usize> {
    loop {
        match source.read(buf) {
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            other => return other,
        }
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

#[cfg(test)]
mod tests {
    use super::*;
    use std::fs::File;
    use std::io::{self, SeekFrom};

    /// A file on a disk with `room` bytes left.
    struct SmallDisk {
        file: File,
        room: usize,
    }

    impl Write for SmallDisk {
        fn write(&mut self, bytes: &[u8]) -> io::Result<usize> {
            if self.room == 0 {
                return Err(io::ErrorKind::StorageFull.into());
            }
            let n = bytes.len().min(self.room);
            let n = self.file.write(&bytes[..n])?;
            self.room -= n;
            Ok(n)
        }

        fn flush(&mut self) -> io::Result<()> {
            self.file.flush()
        }
    }

    impl Seek for SmallDisk {
        fn seek(&mut self, to: SeekFrom) -> io::Result<u64> {
            self.file.seek(to)
        }
    }

    /// Bytes zstd cannot shrink.
    fn noise(n: usize, seed: u64) -> Vec<u8> {
        let mut x = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        (0..n)
            .map(|_| {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                x as u8
            })
            .collect()
    }

    #[test]
    fn a_length_inside_a_record_past_its_end_is_refused_before_any_room_is_made() {
        let string = |s: &str| [(s.len() as u32).to_le_bytes().as_slice(), s.as_bytes()].concat();
        let map = [string("k"), string("v")].concat();
        let channel = [
            vec![1, 0, 0, 0],
            string("/scan"),
            string("bincode"),
            (map.len() as u32).to_le_bytes().to_vec(),
            map,
        ]
        .concat();
        assert_eq!(lengths_fit(0x04, &channel), Ok(()));
        let mut hostile = channel.clone();
        hostile[4..8].copy_from_slice(&u32::MAX.to_le_bytes());
        assert_eq!(lengths_fit(0x04, &hostile), Err(u64::from(u32::MAX)));
        // A string inside the metadata map that runs past the map.
        let mut inside = channel.clone();
        let at = channel.len() - 5;
        inside[at..at + 4].copy_from_slice(&1000u32.to_le_bytes());
        assert_eq!(lengths_fit(0x04, &inside), Err(1000));
        assert!(lengths_fit(0x03, &[0, 0, 255, 255, 255, 255]).is_err());
    }

    #[test]
    fn a_full_disk_is_said_and_keeps_the_chunks_written_before_it() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("full.mcap");
        let disk = SmallDisk {
            file: File::create(&path).unwrap(),
            room: 250_000,
        };
        let writer = ChunkedWriter::start(BufWriter::new(disk), &path, "test", 16).unwrap();
        writer.add_channel(0, "/scan", BTreeMap::new());
        // 10 kB ten times a second: a chunk of 100 kB a second, a minute of them.
        for i in 0..600u64 {
            writer.write(0, i as f64 / 10.0, noise(10_000, i));
        }
        let error = writer.finish().unwrap_err().to_string();
        assert!(error.contains("the disk is full"), "{error}");
        assert!(error.contains("full.mcap"), "{error}");
        let mut times = Vec::new();
        let damage = for_each_message(&path, |m| {
            times.push(m.log_time);
            Ok(())
        })
        .unwrap();
        assert!(damage.is_some(), "the cut-off end is reported");
        // Whole seconds from the start, in order: every chunk that fitted before the disk did.
        assert!(times.len() >= 10, "{} messages kept", times.len());
        assert_eq!(times.len() % 10, 0, "{} messages: a chunk cut", times.len());
        assert_eq!(times[0], 0);
        assert!(times.windows(2).all(|w| w[1] > w[0]));
    }
}
