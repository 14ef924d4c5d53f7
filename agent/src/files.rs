//! Files written for a user (exports, maps, trajectories, reports), whole or not at all: each is
//! written under a temporary name beside its place, synced, and renamed over it only once
//! complete, so a crash, a kill or a full disk never leaves a complete-looking broken file (and
//! never spoils the one an earlier run left there). A full disk is said in words.

use std::fs::File;
use std::io::{self, BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// Why a file could not be written: what was being done to which file.
#[derive(Debug, thiserror::Error)]
#[error("cannot {action} {}: {}", path.display(), explain(error))]
pub struct FileError {
    /// The file asked for.
    pub path: PathBuf,
    /// What failed (create, write, rename).
    pub action: &'static str,
    /// The system's reason (not a `source`: the message says it already).
    pub error: io::Error,
}

impl From<FileError> for io::Error {
    /// For callers that speak `io::Result`: the same kind, the whole message.
    fn from(e: FileError) -> Self {
        io::Error::new(e.error.kind(), e.to_string())
    }
}

fn explain(e: &io::Error) -> String {
    if e.kind() == io::ErrorKind::StorageFull {
        format!("the disk is full ({e}); nothing was left under that name")
    } else {
        e.to_string()
    }
}

/// A file being written: under its temporary name until [`AtomicFile::commit`]; dropped
/// uncommitted (an error on the way), it is removed and nothing takes its place.
#[derive(Debug)]
pub struct AtomicFile {
    path: PathBuf,
    temporary: PathBuf,
    out: Option<BufWriter<File>>,
}

/// The temporary name of `path`: hidden, beside it (a rename stays on one file system), and
/// this process's own.
pub fn temporary_name(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "file".into());
    path.with_file_name(format!(".{name}.{}.part", std::process::id()))
}

impl AtomicFile {
    /// Starts writing `path`.
    pub fn create(path: &Path) -> Result<Self, FileError> {
        let temporary = temporary_name(path);
        let file = File::create(&temporary).map_err(|error| FileError {
            path: path.to_path_buf(),
            action: "create",
            error,
        })?;
        Ok(Self {
            path: path.to_path_buf(),
            temporary,
            out: Some(BufWriter::new(file)),
        })
    }

    /// Flushes, syncs and puts the file in its place.
    pub fn commit(mut self) -> Result<(), FileError> {
        let fail = |action, error| FileError {
            path: self.path.clone(),
            action,
            error,
        };
        let Some(out) = self.out.take() else {
            return Ok(());
        };
        let file = out
            .into_inner()
            .map_err(|e| fail("write", e.into_error()))?;
        file.sync_all().map_err(|e| fail("write", e))?;
        drop(file);
        std::fs::rename(&self.temporary, &self.path).map_err(|e| fail("rename", e))?;
        Ok(())
    }

    fn out(&mut self) -> io::Result<&mut BufWriter<File>> {
        self.out
            .as_mut()
            .ok_or_else(|| io::Error::other("the file is already committed"))
    }
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.out()?.write(buf)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.out()?.flush()
    }
}

impl Seek for AtomicFile {
    fn seek(&mut self, to: SeekFrom) -> io::Result<u64> {
        self.out()?.seek(to)
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if self.out.take().is_some() {
            let _ = std::fs::remove_file(&self.temporary);
        }
    }
}

/// Writes `bytes` to `path`, whole or not at all.
pub fn write(path: &Path, bytes: impl AsRef<[u8]>) -> Result<(), FileError> {
    let mut file = AtomicFile::create(path)?;
    file.write_all(bytes.as_ref()).map_err(|error| FileError {
        path: path.to_path_buf(),
        action: "write",
        error,
    })?;
    file.commit()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_appears_only_whole_and_an_abandoned_one_leaves_the_old_in_place() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("map.yaml");
        write(&path, "first").unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "first");
        // Written halfway and dropped (an error on the way): the old file stays, no trace left.
        {
            let mut file = AtomicFile::create(&path).unwrap();
            file.write_all(b"half of the sec").unwrap();
        }
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "first");
        let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(names.len(), 1, "a temporary file was left behind");
        // Committed: the new one, whole.
        let mut file = AtomicFile::create(&path).unwrap();
        file.write_all(b"second").unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "first");
        file.commit().unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "second");
    }

    #[test]
    fn a_full_disk_is_said_in_words_and_names_the_file() {
        // /dev/full takes no byte: every write fails with ENOSPC, as a full disk does.
        let full = Path::new("/dev/full");
        if !full.exists() {
            panic!("this test needs /dev/full (Linux) to stand in for a full disk");
        }
        let error = std::fs::OpenOptions::new()
            .write(true)
            .open(full)
            .unwrap()
            .write_all(b"a tile")
            .unwrap_err();
        assert_eq!(error.kind(), io::ErrorKind::StorageFull);
        let e = FileError {
            path: PathBuf::from("/robot/exports/map.pgm"),
            action: "write",
            error,
        };
        let text = e.to_string();
        assert!(text.contains("/robot/exports/map.pgm"), "{text}");
        assert!(text.contains("the disk is full"), "{text}");
    }

    #[test]
    fn a_file_in_a_missing_folder_is_refused_by_name() {
        let e = write(Path::new("/no/such/folder/trajectory.txt"), "x").unwrap_err();
        assert!(
            e.to_string().contains("/no/such/folder/trajectory.txt"),
            "{e}"
        );
        assert_eq!(e.action, "create");
    }
}
