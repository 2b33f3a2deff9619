//! Hand-written backward passes for training on the CPU.
//!
//! burn's autodiff records every op of the forward and runs each op's
//! generic backward, one core for the element-wise ones; a denoiser step
//! took three times the official PyTorch code's time on the same machine.
//! Here the denoiser's forward keeps only what its backward needs, the
//! products go to `gemm` without transposed copies, padded keys are skipped
//! rather than masked, dropout masks are recomputed from a seed, and every
//! element-wise kernel runs on all cores. The gradients are checked against
//! burn's autodiff of the same network (`tests.rs`, `tests_vae.rs`); training falls back to
//! burn's autodiff on other devices (WebGPU).

pub mod attention;
pub mod denoiser;
mod layer;
pub mod ops;
mod params;
pub mod vae;

#[cfg(test)]
mod tests;
#[cfg(test)]
mod tests_torch;
#[cfg(test)]
mod tests_vae;

pub use denoiser::{loss_and_grads, Batch};

/// Errors of the hand-written training step.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BackpropError {
    #[error("training batch: {0}")]
    Batch(String),
}
