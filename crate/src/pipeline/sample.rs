//! The guided DDIM loop of plain generation.

use super::{Salad, SaladError};
use crate::denoiser::Conditioning;
use crate::diffusion::Ddim;
use crate::editing::HeatMap;
use crate::text::Tokens;
use burn::tensor::{Device, Tensor};
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};

/// Told after every denoising step; returning false cancels the generation.
pub trait Progress {
    fn step(&mut self, done: usize, total: usize) -> bool;
}

impl<F: FnMut(usize, usize) -> bool> Progress for F {
    fn step(&mut self, done: usize, total: usize) -> bool {
        self(done, total)
    }
}

/// Initial noise [1, T, 7, C] drawn on the host from a ChaCha8 stream, so a
/// seed gives the same noise on every backend and platform.
pub fn initial_noise(seed: u64, frames: usize, channels: usize, device: &Device) -> Tensor<4> {
    let mut rng = rand::rngs::ChaCha8Rng::seed_from_u64(seed);
    let n = frames * 7 * channels;
    let v: Vec<f32> = (0..n).map(|_| StandardNormal.sample(&mut rng)).collect();
    super::tensor_from(v, [1, frames, 7, channels], device)
}

impl Salad {
    /// Text features of a batch of tokenized prompts, padded to one length.
    pub(crate) fn conditioning(&self, prompts: Vec<Tokens>, frames: usize) -> Result<Conditioning, SaladError> {
        let n = prompts.len();
        let f = self.text.forward(prompts)?;
        Ok(Conditioning { text_lengths: f.lengths(), text: f.hidden, motion_lengths: vec![frames; n] })
    }

    /// Classifier-free guided sampling of one prompt: both branches in one batch.
    pub(crate) fn sample(
        &self,
        ddim: &Ddim,
        noise: Tensor<4>,
        tokens: &Tokens,
        guidance: f64,
        progress: &mut dyn Progress,
    ) -> Result<(Tensor<4>, Tensor<2>), SaladError> {
        let t = noise.dims()[1];
        let cond = self.conditioning(vec![self.text.tokenizer().unconditional(), tokens.clone()], t)?;
        let mut heat = HeatMap::default();
        let mut z = noise;
        let total = ddim.timesteps.len();
        for (i, &step) in ddim.timesteps.iter().enumerate() {
            let v = self.denoiser.forward(Tensor::cat(vec![z.clone(), z.clone()], 0), &[step, step], &cond, &mut heat);
            let mut vs = v.chunk(2, 0);
            let (vc, vu) = (vs.pop().unwrap(), vs.pop().unwrap());
            let guided = vu.clone() + (vc - vu) * guidance;
            z = ddim.step(guided, step, z);
            if !progress.step(i + 1, total) {
                return Err(SaladError::Cancelled);
            }
        }
        let heat = heat.sum.map(|h| h / heat.count.max(1) as f64).unwrap_or_else(|| Tensor::zeros([t * 7, tokens.len()], &z.device()));
        Ok((z, heat))
    }
}
