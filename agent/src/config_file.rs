//! Errors of the TOML files the agent reads (worlds, settings, robot descriptions), each naming
//! the file, the line and the key, and a loader that gives them.

use serde::de::DeserializeOwned;
use std::fmt;
use std::path::Path;

/// A file (world, settings, robot description) that cannot be read, with where and why.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FileError {
    /// The file (or built-in world) at fault.
    pub file: String,
    /// 1-based line, 0 when the problem is not on one line.
    pub line: usize,
    /// The key (or section) at fault.
    pub key: String,
    /// What is wrong.
    pub message: String,
}

impl fmt::Display for FileError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match (self.line, self.key.is_empty()) {
            (0, true) => write!(f, "{}: {}", self.file, self.message),
            (0, false) => write!(f, "{}: key `{}`: {}", self.file, self.key, self.message),
            (_, true) => write!(f, "{}:{}: {}", self.file, self.line, self.message),
            (_, false) => write!(
                f,
                "{}:{}: key `{}`: {}",
                self.file, self.line, self.key, self.message
            ),
        }
    }
}

impl std::error::Error for FileError {}

/// Turns a TOML error into file:line: key: message.
pub fn describe_toml_error(file: &str, source: &str, err: &toml::de::Error) -> FileError {
    let message = err.message().trim().to_string();
    let (line, column, key) = match err.span() {
        Some(span) => {
            let (line, column) = line_and_column(source, span.start);
            let quoted = message
                .split('`')
                .nth(1)
                .filter(|_| message.contains("field `"))
                .map(str::to_string);
            let key = quoted.unwrap_or_else(|| key_on_line(source, span.start));
            (line, column, key)
        }
        None => (0, 0, String::new()),
    };
    let section = section_before(source, err.span().map_or(0, |s| s.start));
    let mut message = message;
    if column > 0 {
        message = format!("{message} (column {column}{section})");
    }
    FileError {
        file: file.to_string(),
        line,
        key,
        message,
    }
}

pub(crate) fn line_and_column(source: &str, offset: usize) -> (usize, usize) {
    let before = &source[..offset.min(source.len())];
    let line = before.matches('\n').count() + 1;
    let column = before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1;
    (line, column)
}

fn key_on_line(source: &str, offset: usize) -> String {
    let start = source[..offset.min(source.len())]
        .rfind('\n')
        .map_or(0, |i| i + 1);
    let line = source[start..].lines().next().unwrap_or("");
    match line.split_once('=') {
        Some((key, _)) => key.trim().to_string(),
        None => line.trim().trim_matches(['[', ']']).to_string(),
    }
}

fn section_before(source: &str, offset: usize) -> String {
    let offset = offset.min(source.len());
    let line_end = source[offset..]
        .find('\n')
        .map_or(source.len(), |i| offset + i);
    source[..line_end]
        .lines()
        .rev()
        .map(str::trim)
        .find(|l| l.starts_with('['))
        .map(|l| format!(", in {l}"))
        .unwrap_or_default()
}

/// Reads a TOML file into `T`; errors name the file, line and key.
pub fn load_toml<T: DeserializeOwned>(path: &Path) -> Result<T, FileError> {
    let file = path.display().to_string();
    let source = std::fs::read_to_string(path).map_err(|e| FileError {
        file: file.clone(),
        line: 0,
        key: String::new(),
        message: format!("cannot read it: {e}"),
    })?;
    parse_toml(&source, &file)
}

/// Parses TOML text into `T`; `file` names it in errors.
pub fn parse_toml<T: DeserializeOwned>(source: &str, file: &str) -> Result<T, FileError> {
    toml::from_str(source).map_err(|e| describe_toml_error(file, source, &e))
}
