//! What the training loops of the VAE, the denoiser and the evaluator share.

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
}
