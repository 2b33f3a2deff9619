//! SALAD's denoiser: a skip transformer of skeleto-temporal layers over the
//! VAE's latent tokens, conditioned on the timestep (FiLM) and the text
//! (cross-attention).

pub mod attention;
pub mod data;
pub mod embedding;
pub mod layer;
pub mod model;
pub mod store;
#[cfg(feature = "train")]
pub mod train;

pub use attention::{AttentionController, AttnKind, AttnSite, NoControl, OneBatch, Watched};
pub use model::{Conditioning, Denoiser, DenoiserConfig};

/// Errors of the denoiser: bad configs and bad weights files.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DenoiserError {
    #[error("denoiser config: {0}")]
    Config(String),
    #[error("denoiser weights: {0}")]
    Weights(String),
}

#[cfg(test)]
mod tests;
