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

/// Reads `metadata.yaml`'s text; an error says what is missing or wrong.
fn parse(text: &str) -> Result<Metadata, String> {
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
    let text = std::fs::read_to_string(&metadata_path).map_err(|e| {
        fail(format!(
            "cannot read it ({e}): a bag folder holds the metadata.yaml `ros2 bag record` writes"
        ))
    })?;
    let metadata = parse(&text).map_err(fail)?;
    let asked = Asked {
        zstd_messages: metadata.compression == Compression::ZstdMessage,
        ..*asked
    };
    let mut whole = Ros2Bag::default();
    let mut damages = Vec::new();
    for name in &metadata.files {
        let path = dir.join(name);
        let part = if metadata.compression == Compression::ZstdFile {
            let plain = decompressed(&path)?;
            super::read_file(plain.path(), &asked).map_err(|e| BagError {
                path: path.clone(),
                kind: e.kind,
            })?
        } else {
            super::read_file(&path, &asked)?
        };
        whole.scans.extend(part.scans);
        whole.odometry.extend(part.odometry);
        whole.static_transforms.extend(part.static_transforms);
        damages.extend(part.damage.map(|d| format!("{}: {d}", path.display())));
    }
    // Each file is in time order; a split bag's files follow one another, but a stable sort
    // costs little and holds whatever the recorder did.
    whole
        .scans
        .sort_by(|a, b| a.log_time.total_cmp(&b.log_time));
    whole
        .odometry
        .sort_by(|a, b| a.log_time.total_cmp(&b.log_time));
    whole.damage = (!damages.is_empty()).then(|| damages.join("; "));
    Ok(whole)
}

/// The zstd file `path` decompressed into a temporary file (SQLite reads only files).
fn decompressed(path: &Path) -> Result<tempfile::NamedTempFile, BagError> {
    let fail = |e: std::io::Error| BagError {
        path: path.to_path_buf(),
        kind: Box::new(BagErrorKind::Io(e)),
    };
    let source = std::fs::File::open(path).map_err(fail)?;
    let mut plain = tempfile::NamedTempFile::new().map_err(fail)?;
    zstd::stream::copy_decode(std::io::BufReader::new(source), plain.as_file_mut()).map_err(
        |e| {
            fail(std::io::Error::other(format!(
                "not zstd as metadata.yaml says: {e}"
            )))
        },
    )?;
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
    }
}
