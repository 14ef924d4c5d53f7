//! A bag folder as `ros2 bag record` leaves it: `metadata.yaml` names the storage, the files
//! (several when the bag was split) and any zstd compression, of whole files (`FILE`, each file
//! `.zstd`) or of each message (`MESSAGE`).

use std::path::Path;

use yaml_rust2::{Yaml, YamlLoader};

use super::{Asked, BagError, BagErrorKind, Ros2Bag};

/// How a bag's files or messages are compressed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Compression {
    /// Not compressed.
    None,
    /// Each file is one zstd frame.
    ZstdFile,
    /// Each message's data is one zstd frame.
    ZstdMessage,
}

/// What a bag folder's `metadata.yaml` says of its storage.
#[derive(Debug, PartialEq)]
struct Metadata {
    /// `sqlite3` or `mcap`.
    storage: String,
    /// The bag's files, relative to its folder, in recording order.
    files: Vec<String>,
    compression: Compression,
}

/// The largest `metadata.yaml` read (bytes): rosbag2's are a few kilobytes, a topic's.
const LARGEST_METADATA: u64 = 1 << 20;

/// A file compressed whole may decompress to at most this many times its size: zstd gives
/// bags 2 to 10 times, and a file claiming more is a decompression bomb.
const LARGEST_RATIO: u64 = 64;

/// Counts the aliases (`*name`) of a YAML text as the parser meets them.
#[derive(Default)]
struct Aliases(usize);

impl yaml_rust2::parser::EventReceiver for Aliases {
    fn on_event(&mut self, event: yaml_rust2::Event) {
        self.0 += usize::from(matches!(event, yaml_rust2::Event::Alias(_)));
    }
}

/// Reads `metadata.yaml`'s text; an error says what is missing or wrong.
fn parse(text: &str) -> Result<Metadata, String> {
    // rosbag2 writes no aliases, and the loader copies an alias's whole value each time it is
    // used: a few lines of nested aliases would take all memory.
    let mut aliases = Aliases::default();
    yaml_rust2::parser::Parser::new_from_str(text)
        .load(&mut aliases, true)
        .map_err(|e| format!("not YAML: {e}"))?;
    if aliases.0 > 0 {
        return Err(format!(
            "{} YAML aliases (*name): rosbag2 writes none, and they are not read",
            aliases.0
        ));
    }
    let documents = YamlLoader::load_from_str(text).map_err(|e| format!("not YAML: {e}"))?;
    let info = &documents
        .first()
        .ok_or("empty: a bag's metadata.yaml holds rosbag2_bagfile_information")?["rosbag2_bagfile_information"];
    if info.is_badvalue() {
        return Err("no rosbag2_bagfile_information: not a rosbag2 bag's metadata".into());
    }
    let text_of = |key: &str| info[key].as_str().map(str::to_owned);
    let storage = text_of("storage_identifier").ok_or("no storage_identifier")?;
    if !matches!(storage.as_str(), "sqlite3" | "mcap") {
        return Err(format!(
            "storage_identifier {storage:?}: only \"sqlite3\" and \"mcap\" bags are read"
        ));
    }
    let files: Vec<String> = match &info["relative_file_paths"] {
        Yaml::Array(paths) => paths
            .iter()
            .map(|p| p.as_str().map(str::to_owned))
            .collect::<Option<_>>()
            .ok_or("relative_file_paths holds something other than file names")?,
        _ => return Err("no relative_file_paths: which files hold the bag?".into()),
    };
    if files.is_empty() {
        return Err("relative_file_paths is empty: the bag holds no file".into());
    }
    let format = text_of("compression_format").unwrap_or_default();
    let mode = text_of("compression_mode").unwrap_or_default();
    let compression = match (format.as_str(), mode.to_ascii_uppercase().as_str()) {
        ("", _) | (_, "" | "NONE") => Compression::None,
        ("zstd", "FILE") => Compression::ZstdFile,
        ("zstd", "MESSAGE") => Compression::ZstdMessage,
        _ => {
            return Err(format!(
                "compression {format:?} of mode {mode:?}: only zstd, of files or of messages, is read"
            ));
        }
    };
    Ok(Metadata {
        storage,
        files,
        compression,
    })
}

/// Reads every file of the bag folder `dir`, in turn, as one bag.
pub(super) fn read_folder(dir: &Path, asked: &Asked<'_>) -> Result<Ros2Bag, BagError> {
    let metadata_path = dir.join("metadata.yaml");
    let fail = |what: String| BagError {
        path: metadata_path.clone(),
        kind: Box::new(BagErrorKind::Metadata(what)),
    };
    let size = std::fs::metadata(&metadata_path).map_or(0, |m| m.len());
    if size > LARGEST_METADATA {
        return Err(fail(format!(
            "{size} bytes: a bag's metadata.yaml is a few kilobytes, this one is not read"
        )));
    }
    let text = std::fs::read_to_string(&metadata_path).map_err(|e| {
        fail(format!(
            "cannot read it ({e}): a bag folder holds the metadata.yaml `ros2 bag record` writes \
             when it stops (a recorder killed before that leaves none: give the bag's .db3 or \
             .mcap file itself)"
        ))
    })?;
    let metadata = parse(&text).map_err(fail)?;
    let asked = Asked {
        zstd_messages: metadata.compression == Compression::ZstdMessage,
        ..*asked
    };
    let mut whole = Ros2Bag::default();
    for name in &metadata.files {
        let path = dir.join(name);
        let part = if metadata.compression == Compression::ZstdFile {
            decompressed(&path).and_then(|plain| {
                super::read_file(plain.path(), &asked).map_err(|e| BagError {
                    path: path.clone(),
                    kind: e.kind,
                })
            })
        } else {
            super::read_file(&path, &asked)
        };
        // As for one file cut short: what came before the damage is kept, nothing after it
        // (a gap in the middle of a run would throw the tracker), once there are scans.
        let part = match part {
            Ok(part) => part,
            Err(e) if !whole.scans.is_empty() => {
                whole.damage = Some(e.to_string());
                break;
            }
            Err(e) => return Err(e),
        };
        whole.scans.extend(part.scans);
        whole.odometry.extend(part.odometry);
        whole.static_transforms.extend(part.static_transforms);
        if let Some(damage) = part.damage {
            whole.damage = Some(format!("{}: {damage}", path.display()));
            break;
        }
    }
    // Each file is in time order; a split bag's files follow one another, but a stable sort
    // costs little and holds whatever the recorder did.
    whole
        .scans
        .sort_by(|a, b| a.log_time.total_cmp(&b.log_time));
    whole
        .odometry
        .sort_by(|a, b| a.log_time.total_cmp(&b.log_time));
    Ok(whole)
}

/// The zstd file `path` decompressed into a temporary file (SQLite reads only files), at most
/// [`LARGEST_RATIO`] times its size.
fn decompressed(path: &Path) -> Result<tempfile::NamedTempFile, BagError> {
    use std::io::{Read, Write};
    let fail = |e: std::io::Error| BagError {
        path: path.to_path_buf(),
        kind: Box::new(BagErrorKind::Io(e)),
    };
    let source = std::fs::File::open(path).map_err(fail)?;
    let size = source.metadata().map_err(fail)?.len();
    let largest = size.saturating_mul(LARGEST_RATIO).max(1 << 20);
    let mut decoder = zstd::stream::Decoder::new(source).map_err(fail)?;
    let mut plain = tempfile::NamedTempFile::new().map_err(fail)?;
    let mut buffer = vec![0u8; 1 << 16];
    let mut written = 0u64;
    loop {
        let n = decoder.read(&mut buffer).map_err(|e| {
            fail(std::io::Error::other(format!(
                "not zstd as metadata.yaml says (compression_mode FILE): {e}"
            )))
        })?;
        if n == 0 {
            break;
        }
        written += n as u64;
        if written > largest {
            return Err(fail(std::io::Error::other(format!(
                "decompresses to more than {LARGEST_RATIO} times its {size} bytes: not a bag"
            ))));
        }
        plain.write_all(&buffer[..n]).map_err(|e| {
            fail(std::io::Error::other(format!(
                "cannot write it decompressed to {}: {e}",
                plain.path().display()
            )))
        })?;
    }
    plain.flush().map_err(fail)?;
    Ok(plain)
}

#[cfg(test)]
mod tests {
    use super::*;

    const HUMBLE: &str = "rosbag2_bagfile_information:
  version: 5
  storage_identifier: sqlite3
  duration:
    nanoseconds: 20000000000
  starting_time:
    nanoseconds_since_epoch: 1700000000000000000
  message_count: 1200
  topics_with_message_count:
    - topic_metadata:
        name: /scan
        type: sensor_msgs/msg/LaserScan
        serialization_format: cdr
        offered_qos_profiles: \"- history: 3\\n  depth: 0\"
      message_count: 200
  compression_format: \"\"
  compression_mode: \"\"
  relative_file_paths:
    - run_0.db3
    - run_1.db3
  files:
    - path: run_0.db3
      starting_time:
        nanoseconds_since_epoch: 1700000000000000000
      duration:
        nanoseconds: 10000000000
      message_count: 600
";

    #[test]
    fn reads_what_a_bag_folder_says_and_names_what_it_lacks() {
        assert_eq!(
            parse(HUMBLE).unwrap(),
            Metadata {
                storage: "sqlite3".into(),
                files: vec!["run_0.db3".into(), "run_1.db3".into()],
                compression: Compression::None,
            }
        );
        let zstd = HUMBLE
            .replace("compression_format: \"\"", "compression_format: zstd")
            .replace("compression_mode: \"\"", "compression_mode: FILE");
        assert_eq!(parse(&zstd).unwrap().compression, Compression::ZstdFile);
        let message = zstd.replace("mode: FILE", "mode: MESSAGE");
        assert_eq!(
            parse(&message).unwrap().compression,
            Compression::ZstdMessage
        );
        for (text, said) in [
            ("", "empty"),
            ("a: [", "not YAML"),
            ("other: 1\n", "no rosbag2_bagfile_information"),
            (
                &HUMBLE.replace("  storage_identifier: sqlite3\n", ""),
                "no storage_identifier",
            ),
            (
                &HUMBLE.replace(
                    "storage_identifier: sqlite3",
                    "storage_identifier: rosbag_v2",
                ),
                "storage_identifier \"rosbag_v2\"",
            ),
            (
                &HUMBLE.replace(
                    "  relative_file_paths:\n    - run_0.db3\n    - run_1.db3\n",
                    "",
                ),
                "no relative_file_paths",
            ),
            (
                &zstd.replace("compression_format: zstd", "compression_format: lz4"),
                "compression \"lz4\"",
            ),
            (
                "a: &a [x, x]\nb: &b [*a, *a]\nrosbag2_bagfile_information: *b\n",
                "3 YAML aliases",
            ),
        ] {
            let e = parse(text).unwrap_err();
            assert!(e.contains(said), "{text:?}: {e}");
        }
        let dir = tempfile::tempdir().unwrap();
        let asked = Asked {
            scan: "/scan",
            odom: None,
            zstd_messages: false,
        };
        let e = read_folder(dir.path(), &asked).unwrap_err().to_string();
        assert!(
            e.contains("metadata.yaml: cannot read it") && e.contains("ros2 bag record"),
            "{e}"
        );
        std::fs::write(dir.path().join("metadata.yaml"), HUMBLE).unwrap();
        let e = read_folder(dir.path(), &asked).unwrap_err().to_string();
        assert!(e.contains("run_0.db3: cannot read"), "{e}");
        // A split bag whose second file is damaged: the first's scans, and the damage said.
        super::super::sqlite_bag::tests::write_db3(&dir.path().join("run_0.db3"));
        std::fs::write(
            dir.path().join("run_1.db3"),
            b"SQLite format 3\0 and then garbage",
        )
        .unwrap();
        let bag = read_folder(dir.path(), &asked).unwrap();
        assert_eq!(bag.scans.len(), 3);
        let damage = bag.damage.expect("the damage is said");
        assert!(damage.contains("run_1.db3"), "{damage}");
        // Damaged from its first file, nothing is read.
        std::fs::rename(dir.path().join("run_1.db3"), dir.path().join("run_0.db3")).unwrap();
        let e = read_folder(dir.path(), &asked).unwrap_err().to_string();
        assert!(e.contains("run_0.db3"), "{e}");
        // Too large a metadata.yaml is not read.
        let huge = format!("{HUMBLE}#{}\n", "x".repeat(LARGEST_METADATA as usize));
        std::fs::write(dir.path().join("metadata.yaml"), huge).unwrap();
        let e = read_folder(dir.path(), &asked).unwrap_err().to_string();
        assert!(e.contains("is not read"), "{e}");
    }
}
