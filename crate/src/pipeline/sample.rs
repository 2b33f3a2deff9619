//! The guided DDIM loops as step-wise jobs: a host advances a job one
//! denoising step at a time, so it can report progress, cancel, or (in the
//! browser) yield to the event loop between steps. Native `Salad::generate`
//! and the wasm engine drive the same jobs.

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

/// A finished denoising: the clean latents [1, T, 7, C], the mean
/// cross-attention heat [T·7, L] of the conditional branch, and its prompt.
pub struct Latents {
    pub z: Tensor<4>,
    pub heat: Tensor<2>,
    pub tokens: Tokens,
}

/// A denoising loop advanced one step at a time.
pub trait Job {
    /// Run the next DDIM step (no-op once all are done).
    fn step(&mut self, salad: &Salad);
    fn done(&self) -> usize;
    fn total(&self) -> usize;
    /// The outputs, one per generated motion.
    fn latents(self) -> Vec<Latents>;
}

/// Classifier-free guidance: `u + w (c − u)`.
pub(crate) fn guide(cond: Tensor<4>, uncond: Tensor<4>, w: f64) -> Tensor<4> {
    uncond.clone() + (cond - uncond) * w
}

/// The running cross-attention sum as a mean, or zeros if nothing was seen.
pub(crate) fn mean_heat(sum: Option<Tensor<2>>, count: usize, rows: usize, cols: usize, device: &Device) -> Tensor<2> {
    sum.map(|h| h / count.max(1) as f64).unwrap_or_else(|| Tensor::zeros([rows, cols], device))
}

/// Plain generation of one prompt: both guidance branches in one batch.
pub struct GenerateJob {
    ddim: Ddim,
    cond: Conditioning,
    guidance: f64,
    z: Tensor<4>,
    heat: HeatMap,
    tokens: Tokens,
    next: usize,
}

impl Salad {
    /// Text features of a batch of tokenized prompts, padded to one length.
    pub(crate) fn conditioning(&self, prompts: Vec<Tokens>, frames: usize) -> Result<Conditioning, SaladError> {
        let n = prompts.len();
        let f = self.text.forward(prompts)?;
        Ok(Conditioning { text_lengths: f.lengths(), text: f.hidden, motion_lengths: vec![frames; n] })
    }

    /// A checked generation request as a job: tokenized, encoded, noised.
    pub fn start_generate(&self, r: &super::GenerateRequest) -> Result<GenerateJob, SaladError> {
        self.check(r)?;
        let tokens = self.text.tokenizer().encode(&r.prompt)?;
        let t = r.frames / 4;
        let ddim = Ddim::new(self.schedule.clone(), r.steps).map_err(SaladError::Argument)?;
        let cond = self.conditioning(vec![self.text.tokenizer().unconditional(), tokens.clone()], t)?;
        let z = initial_noise(r.seed, t, self.vae.config.latent_dim, &self.device());
        Ok(GenerateJob { ddim, cond, guidance: r.guidance, z, heat: HeatMap::default(), tokens, next: 0 })
    }

    /// Drive a job to the end natively, telling `progress` after every step.
    pub fn run(&self, mut job: impl Job, progress: &mut dyn Progress) -> Result<Vec<Latents>, SaladError> {
        while job.done() < job.total() {
            job.step(self);
            if !progress.step(job.done(), job.total()) {
                return Err(SaladError::Cancelled);
            }
        }
        Ok(job.latents())
    }
}

impl Job for GenerateJob {
    fn step(&mut self, s: &Salad) {
        let Some(&step) = self.ddim.timesteps.get(self.next) else { return };
        let x = Tensor::cat(vec![self.z.clone(), self.z.clone()], 0);
        let v = s.denoiser.forward(x, &[step, step], &self.cond, &mut self.heat);
        let mut vs = v.chunk(2, 0);
        let (vc, vu) = (vs.pop().unwrap(), vs.pop().unwrap());
        self.z = self.ddim.step(guide(vc, vu, self.guidance), step, self.z.clone());
        self.next += 1;
    }

    fn done(&self) -> usize {
        self.next
    }

    fn total(&self) -> usize {
        self.ddim.timesteps.len()
    }

    fn latents(self) -> Vec<Latents> {
        let rows = self.z.dims()[1] * 7;
        let heat = mean_heat(self.heat.sum, self.heat.count, rows, self.tokens.len(), &self.z.device());
        vec![Latents { z: self.z, heat, tokens: self.tokens }]
    }
}
