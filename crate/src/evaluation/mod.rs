//! Evaluation of generated motion: physical plausibility ([`physics`]: foot
//! skating, floor penetration, jitter) and the project's own learned
//! evaluator ([`encoders`], trained by [`train`]) behind the text-to-motion
//! [`metrics`]. Reconstruction MPJPE lives with the VAE ([`crate::vae::eval`]).

#[cfg(not(target_arch = "wasm32"))]
pub mod edit_cases;
pub mod edits;
pub mod encoders;
pub mod families;
#[cfg(not(target_arch = "wasm32"))]
pub mod metrics;
pub mod physics;
#[cfg(feature = "train")]
pub mod train;

pub use encoders::{Evaluator, EvaluatorConfig};
pub use physics::{physics, PhysicsStats};

/// Errors of the evaluator: its config, weights, training and metrics.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error("evaluator config: {0}")]
    Config(String),
    #[error("evaluator weights: {0}")]
    Weights(#[from] crate::store::StoreError),
    #[error(transparent)]
    Text(#[from] crate::text::TextError),
    /// Too few clips or codes for what was asked.
    #[error("{0}")]
    TooFew(String),
    #[error("tensor data: {0}")]
    Tensor(String),
    #[cfg(feature = "train")]
    #[error(transparent)]
    Train(#[from] crate::training::TrainError),
}
