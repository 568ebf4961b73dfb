//! The crate's typed errors. Every variant that concerns a file names it.

use std::path::PathBuf;
use vp2p_core::names::Shown;

pub type Result<T, E = SynthError> = std::result::Result<T, E>;

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SynthError {
    #[error("{}: cannot write: {source}", path.shown())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: cannot encode the image: {source}", path.shown())]
    Image {
        path: PathBuf,
        #[source]
        source: image::ImageError,
    },
    #[error("invalid synthesis parameters: {what}")]
    InvalidOptions { what: String },
    #[error("cannot build a pool of {threads} threads: {source}")]
    ThreadPool {
        threads: usize,
        #[source]
        source: rayon::ThreadPoolBuildError,
    },
}

impl SynthError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        SynthError::Io { path: path.into(), source }
    }
}
