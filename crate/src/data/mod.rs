//! Datasets: `.npy` files, the HumanML3D folder format, the converters from
//! the shared motion capture, captions, and the dataset builder.

pub mod amc;
pub mod balance;
pub mod builder;
pub mod captions;
pub mod convert;
pub mod loader;
pub mod npy;
pub mod retarget;
pub mod sources;

use std::path::PathBuf;

/// The non-empty, trimmed lines of a list file.
pub type Lines = Vec<String>;

/// Why the shared data, a dataset folder or a user's motion file could not be
/// read or built; each names the file (and line) that was wrong.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    /// A file of a built dataset that is missing or unreadable.
    #[error("{}: {source} (rebuild the dataset: salad build-dataset)", path.display())]
    Dataset { path: PathBuf, source: std::io::Error },
    #[error("{}: {source}", path.display())]
    Json { path: PathBuf, source: serde_json::Error },
    #[error("{}: {message}", path.display())]
    Invalid { path: PathBuf, message: String },
    #[error("{}: line {line}: {message}", path.display())]
    Line { path: PathBuf, line: usize, message: String },
    #[error("{}: {source}", path.display())]
    Motion { path: PathBuf, source: crate::motion::MotionError },
    #[error("{}: {source}", path.display())]
    Caption { path: PathBuf, source: captions::CaptionError },
    #[error("{}: {source}", path.display())]
    Rig { path: PathBuf, source: retarget::RigError },
    #[error(transparent)]
    Bvh(#[from] crate::bvh::BvhError),
    #[error(transparent)]
    Amc(#[from] amc::AmcError),
    #[error(transparent)]
    Npy(#[from] npy::NpyError),
    #[error(transparent)]
    Stats(#[from] crate::motion::MotionError),
}

impl DataError {
    pub(crate) fn io(path: &std::path::Path) -> impl FnOnce(std::io::Error) -> DataError + '_ {
        move |source| DataError::Io { path: path.to_path_buf(), source }
    }
    pub(crate) fn invalid(path: &std::path::Path, message: impl Into<String>) -> DataError {
        DataError::Invalid { path: path.to_path_buf(), message: message.into() }
    }
}
