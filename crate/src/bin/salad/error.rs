//! The command line's error: every library error it can meet, and the
//! messages of its own argument checks. `main` prints it and exits with 1.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum CliError {
    /// A flag, value or combination the command cannot run with.
    #[error("{0}")]
    Usage(String),
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    /// An error of what a file holds, with the file's name.
    #[error("{}: {source}", path.display())]
    File { path: PathBuf, source: Box<CliError> },
    #[error(transparent)]
    Data(#[from] salad::data::DataError),
    #[error(transparent)]
    Npy(#[from] salad::data::npy::NpyError),
    #[error(transparent)]
    Caption(#[from] salad::data::captions::CaptionError),
    #[error(transparent)]
    Balance(#[from] salad::data::balance::BalanceError),
    #[error(transparent)]
    Bvh(#[from] salad::bvh::BvhError),
    #[error(transparent)]
    Export(#[from] salad::bvh::ExportError),
    #[error(transparent)]
    Motion(#[from] salad::motion::MotionError),
    #[error(transparent)]
    Salad(#[from] salad::pipeline::SaladError),
    #[error(transparent)]
    Text(#[from] salad::text::TextError),
    #[error(transparent)]
    Vae(#[from] salad::vae::VaeError),
    #[error(transparent)]
    Denoiser(#[from] salad::denoiser::DenoiserError),
    #[error(transparent)]
    Train(#[from] salad::training::TrainError),
    #[error(transparent)]
    Eval(#[from] salad::evaluation::EvalError),
    #[error(transparent)]
    Family(#[from] salad::evaluation::families::FamilyError),
    #[error(transparent)]
    EditCase(#[from] salad::evaluation::edit_cases::EditCaseError),
    #[error(transparent)]
    Strip(#[from] salad::render::strip::StripError),
}

/// The command's own checks say what was wrong in words.
impl From<String> for CliError {
    fn from(m: String) -> Self {
        CliError::Usage(m)
    }
}

impl From<&str> for CliError {
    fn from(m: &str) -> Self {
        CliError::Usage(m.to_string())
    }
}

/// `map_err` for a file operation.
pub fn io(path: &std::path::Path) -> impl FnOnce(std::io::Error) -> CliError + '_ {
    move |source| CliError::Io { path: path.to_path_buf(), source }
}

/// `map_err` for an error about what the file at `path` holds.
pub fn at<E: Into<CliError>>(path: &std::path::Path) -> impl FnOnce(E) -> CliError + '_ {
    move |e| CliError::File { path: path.to_path_buf(), source: Box::new(e.into()) }
}
