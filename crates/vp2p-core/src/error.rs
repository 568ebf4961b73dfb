//! The library's typed errors: failures of the input, the model or the environment. Every
//! variant that concerns a file names it. A registration that runs but finds no pose is not an
//! error: it is an outcome of the pipeline (`register::RegisterOutcome`, feature `onnx`). This
//! module imports nothing of the pipeline.

use crate::names::Shown;
use std::path::PathBuf;

pub type Result<T, E = Error> = std::result::Result<T, E>;

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    #[error("{}: cannot read: {source}", path.shown())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: truncated at byte {offset}: {}", path.shown(), clean(what))]
    Truncated { path: PathBuf, offset: u64, what: String },
    #[error("{}: size {len} bytes is not a multiple of the {record}-byte record", path.shown())]
    RecordSize { path: PathBuf, len: u64, record: usize },
    #[error("{}: non-finite value ({value}) in point {index} at byte {offset}", path.shown())]
    NonFinite { path: PathBuf, index: usize, offset: u64, value: f32 },
    #[error("{}: the cloud holds no points", path.shown())]
    EmptyCloud { path: PathBuf },
    #[error("{}: bad header (line {line}): {}", path.shown(), clean(what))]
    Header { path: PathBuf, line: usize, what: String },
    #[error("{}: malformed data (line {line}): {}", path.shown(), clean(what))]
    Malformed { path: PathBuf, line: usize, what: String },
    /// Binary data that cannot be what its header says (a compressed block that does not
    /// decompress, or not to the announced size).
    #[error("{}: corrupt data at byte {offset}: {}", path.shown(), clean(what))]
    Corrupt { path: PathBuf, offset: u64, what: String },
    /// The decoder's word, on one line (some decoders end theirs with line breaks).
    #[error("{}: unreadable image: {}", path.shown(), one_line(&source.to_string()))]
    Image {
        path: PathBuf,
        #[source]
        source: image::ImageError,
    },
    /// On one line: JSON keys and values it quotes may hold line breaks.
    #[error("{}: bad calibration: {}", path.shown(), one_line(what))]
    Calibration { path: PathBuf, what: String },
    #[error("{}: {}", path.shown(), clean(what))]
    Layout { path: PathBuf, what: String },
    #[error("{}: unsupported: {}", path.shown(), clean(what))]
    Unsupported { path: PathBuf, what: String },
    /// A path that is not a regular file where one is read (a FIFO, a device, a folder...):
    /// refused before it is opened, so that nothing blocks or reads without end.
    #[error("{}: not a regular file ({kind})", path.shown())]
    NotRegularFile { path: PathBuf, kind: String },
    /// A file larger than its reader accepts ([`crate::io::Limits`]), refused before it is read.
    #[error("{}: too large: {len} bytes, more than the {limit} bytes this reader accepts ({})", path.shown(), clean(what))]
    TooLarge { path: PathBuf, len: u64, limit: u64, what: String },
    /// A cloud with more points than [`crate::io::Limits::max_cloud_points`], refused before
    /// its points are stored.
    #[error("{}: {count} points, more than the {limit} points a cloud may hold", path.shown())]
    TooManyPoints { path: PathBuf, count: u64, limit: u64 },
    /// An image larger than [`crate::io::Limits`] allows, refused before it is decoded.
    #[error("{}: image is {width} x {height} pixels, more than {}", path.shown(), clean(what))]
    ImageTooLarge { path: PathBuf, width: u32, height: u32, what: String },
    /// A cloud none of whose points is usable (all beyond the range the pipeline takes).
    #[error("{}: no point left: {}", path.shown(), clean(what))]
    NoPointsLeft { path: PathBuf, what: String },
    /// A file that cannot be written (outputs are written to a temporary file, then renamed).
    #[error("{}: cannot write: {source}", path.shown())]
    Write {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A folder locked by another run (its lock file is `path`).
    #[error("{}: {}", path.shown(), clean(what))]
    Locked { path: PathBuf, what: String },
    /// A shard folder of `vp2p bench --shard` that cannot be merged with the others (another
    /// run's, missing, duplicated, incomplete); `path` is the folder.
    #[error("{}: {}", path.shown(), clean(what))]
    Shard { path: PathBuf, what: String },
    #[error("invalid intrinsics: {}", clean(what))]
    InvalidIntrinsics { what: String },
    #[error("invalid input: {}", clean(what))]
    InvalidInput { what: String },
    /// A model that does not fit the export contract (inputs, outputs, metadata), or that ONNX
    /// Runtime cannot load or run; `path` is the file (or `<embedded default model>`).
    /// On one line: metadata keys and values it quotes may hold line breaks.
    #[error("{}: {}", path.shown(), one_line(what))]
    Model { path: PathBuf, what: String },
    /// ONNX Runtime itself: the shared library is missing or unusable.
    #[error("ONNX Runtime: {}", clean(what))]
    Runtime { what: String },
}

/// `text` with every run of whitespace, line breaks included, made one space, and any other
/// control character (a NUL) escaped.
fn one_line(text: &str) -> String {
    clean(&text.split_whitespace().collect::<Vec<_>>().join(" "))
}

/// `text` (what a message quotes of a file or a user: keys, values, names) with its control
/// characters escaped (`\n`, `\u{0}`), so that the message stays one line and shows them.
fn clean(text: &str) -> String {
    crate::names::shown_text(text)
}

impl Error {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io { path: path.into(), source }
    }
    pub(crate) fn calib(path: impl Into<PathBuf>, what: impl Into<String>) -> Self {
        Error::Calibration { path: path.into(), what: what.into() }
    }
    pub(crate) fn layout(path: impl Into<PathBuf>, what: impl Into<String>) -> Self {
        Error::Layout { path: path.into(), what: what.into() }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_escape_control_characters_in_names_and_quoted_text() {
        let e = Error::Malformed {
            path: PathBuf::from("a\nb.csv"),
            line: 3,
            what: "'x\0y' is not a number\nsecond line".into(),
        };
        let text = e.to_string();
        assert_eq!(
            text,
            "a\\nb.csv: malformed data (line 3): 'x\\u{0}y' is not a number\\nsecond line"
        );
        assert!(!text.contains(['\n', '\0']));
        let e =
            Error::Calibration { path: PathBuf::from("c.txt"), what: "key\0 on\ntwo lines".into() };
        assert_eq!(e.to_string(), "c.txt: bad calibration: key\\u{0} on two lines");
    }
}
