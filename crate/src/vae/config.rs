//! Hyper-parameters of the skeleto-temporal VAE (`options/vae_option.py`).

use serde::{Deserialize, Serialize};

/// Architecture of the VAE. The pooling hierarchy (22 → 12 → 7 joints, each
/// level halving time) is fixed by the skeleton topology, not configured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VaeConfig {
    /// Width C of every joint feature, and of the latent per body part
    /// (the official `latent_dim`: one number for both).
    pub latent_dim: usize,
    /// Temporal kernel size of every TempConv (odd; padding keeps the length).
    pub kernel_size: usize,
    /// Dropout at the end of every residual block (training only).
    pub dropout: f64,
    /// Residual ST blocks per convolved level: the official
    /// `n_extra_layers + 1` = 2.
    pub blocks_per_level: usize,
}

impl VaeConfig {
    /// The official defaults: latent 32, kernel 3, dropout 0.1, two residual
    /// blocks per level, GELU, no normalisation.
    pub fn paper() -> Self {
        VaeConfig { latent_dim: 32, kernel_size: 3, dropout: 0.1, blocks_per_level: 2 }
    }

    /// The browser preset: the same as [`VaeConfig::paper`]. The VAE has only
    /// 0.16 M parameters (650 KB of f32) and decoding 196 frames costs a few
    /// MFLOP, so there is nothing to gain from shrinking it; and the browser
    /// must decode the latents the denoiser was trained on, which only the
    /// very weights the denoiser was trained against can do.
    pub fn web() -> Self {
        Self::paper()
    }

    pub fn validate(&self) -> Result<(), super::VaeError> {
        let bad = |m: String| Err(super::VaeError::Config(m));
        if self.latent_dim == 0 {
            return bad("latent_dim must be positive".into());
        }
        if self.kernel_size.is_multiple_of(2) {
            return bad(format!("kernel_size must be odd, got {}", self.kernel_size));
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return bad(format!("dropout must be in [0, 1), got {}", self.dropout));
        }
        Ok(())
    }
}

impl Default for VaeConfig {
    fn default() -> Self {
        Self::paper()
    }
}
