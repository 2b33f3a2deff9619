//! One training loop for the VAE, the denoiser and the evaluator.
//!
//! - [`run`]: the loop: learning-rate schedule, steps, validation, best
//!   weights, checkpoints every few minutes, resume, `log.jsonl`; each model
//!   is a [`Task`] that supplies only its batch, loss and validation;
//! - [`schedule`]: linear warm-up and step decays;
//! - [`checkpoint`]: the files a resumed run goes on from;
//! - [`log`]: the JSON-lines log and the checkpoint clock;
//! - `progress`: a terminal progress bar (feature `cli`).

pub mod checkpoint;
pub mod log;
#[cfg(feature = "cli")]
pub mod progress;
pub mod run;
pub mod schedule;

pub use checkpoint::RngState;
pub use log::{CheckpointClock, RunLog};
#[cfg(feature = "cli")]
pub use progress::Progress;
pub use run::{run, LoopConfig, Observer, Quiet, Run, Summary, Task, Terms, Validation};
pub use schedule::LrSchedule;

use std::path::PathBuf;

/// Why a training run stops.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    #[error("checkpoint {}: {message}", path.display())]
    Checkpoint { path: PathBuf, message: String },
    /// The run's settings do not fit its data, checkpoint or starting weights.
    #[error("{0}")]
    Config(String),
    #[error("step {step}: the loss is {loss} (diverged); lower the learning rate")]
    Diverged { step: usize, loss: f64 },
    /// A batch could not be assembled (a caption missing from the feature cache).
    #[error("training batch: {0}")]
    Data(String),
    #[error("the run's observer: {0}")]
    Observer(Box<dyn std::error::Error + Send + Sync>),
    #[error(transparent)]
    Denoiser(#[from] crate::denoiser::DenoiserError),
    #[error(transparent)]
    Backprop(#[from] crate::backprop::BackpropError),
    #[error(transparent)]
    Vae(#[from] crate::vae::VaeError),
    /// Boxed: an evaluator error may itself carry a training error.
    #[error(transparent)]
    Eval(Box<crate::evaluation::EvalError>),
}

impl From<crate::evaluation::EvalError> for TrainError {
    fn from(e: crate::evaluation::EvalError) -> Self {
        TrainError::Eval(Box::new(e))
    }
}

/// `map_err` for a file operation of a run.
pub(crate) fn io(path: &std::path::Path) -> impl Fn(std::io::Error) -> TrainError + '_ {
    move |source| TrainError::Io { path: path.to_path_buf(), source }
}
