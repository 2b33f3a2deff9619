//! DDIM inversion: the latent of a real motion (a user's capture, encoded by
//! the VAE) taken back up the sampler's steps to the noise from which the
//! sampler regenerates it. The attention edits replay one noise for the
//! source and the edited generation, so with the inverted noise they edit
//! the capture. Inversion follows the conditional prediction alone
//! (guidance 1), as null-text inversion's first stage does: guided
//! inversion drifts; the edit may then sample with any guidance.

use super::sample::Latents;
use super::{Job, Progress, Salad, SaladError};
use crate::denoiser::{Conditioning, NoControl};
use crate::diffusion::Ddim;
use crate::text::Tokens;
use burn::tensor::Tensor;

/// A latent taken up the DDIM timesteps one step at a time.
pub struct InvertJob {
    ddim: Ddim,
    timesteps: Vec<usize>,
    cond: Conditioning,
    z: Tensor<4>,
    tokens: Tokens,
    next: usize,
}

impl Salad {
    /// A checked inversion of the clean latent `z0` `[1, T, 7, C]` under the
    /// prompt that describes it, over `steps` DDIM steps (those of the edit
    /// that follows).
    pub fn start_invert(&self, z0: Tensor<4>, prompt: &str, steps: usize) -> Result<InvertJob, SaladError> {
        let [b, t, parts, c] = z0.dims();
        if b != 1 || parts != 7 || c != self.vae.config.latent_dim {
            return Err(SaladError::Argument(format!(
                "a latent to invert is [1, T, 7, {}], got {:?}",
                self.vae.config.latent_dim,
                z0.dims()
            )));
        }
        self.check(&super::GenerateRequest { prompt: prompt.into(), frames: t * 4, steps, guidance: 1.0, seed: 0 })?;
        let tokens = self.text.tokenizer().encode(prompt)?;
        let cond = self.conditioning(vec![tokens.clone()], vec![t])?;
        let ddim = Ddim::new(self.schedule.clone(), steps).map_err(|e| SaladError::Argument(e.to_string()))?;
        let timesteps = ddim.inversion_timesteps();
        Ok(InvertJob { ddim, timesteps, cond, z: z0, tokens, next: 0 })
    }

    /// The noise `[1, T, 7, C]` from which `steps` DDIM steps regenerate `z0`.
    pub fn invert(
        &self,
        z0: Tensor<4>,
        prompt: &str,
        steps: usize,
        progress: &mut dyn Progress,
    ) -> Result<Tensor<4>, SaladError> {
        let job = self.start_invert(z0, prompt, steps)?;
        let l = self.run(job, progress)?;
        Ok(l.into_iter().next().expect("one latent").z)
    }
}

impl Job for InvertJob {
    fn step(&mut self, s: &Salad) {
        let Some(&t) = self.timesteps.get(self.next) else { return };
        let from = self.next.checked_sub(1).map(|i| self.timesteps[i]);
        let v = s.denoiser.forward(self.z.clone(), &[t], &self.cond, &mut NoControl);
        self.z = self.ddim.invert_step(v, from, t, self.z.clone());
        self.next += 1;
    }

    fn done(&self) -> usize {
        self.next
    }

    fn total(&self) -> usize {
        self.timesteps.len()
    }

    /// The inverted noise (no attention is recorded).
    fn latents(self) -> Vec<Latents> {
        let rows = self.z.dims()[1] * 7;
        let heat = Tensor::zeros([rows, self.tokens.len()], &self.z.device());
        vec![Latents { z: self.z, heat, tokens: self.tokens }]
    }
}
