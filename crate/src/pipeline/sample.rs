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
    /// Steps done, and in all.
    fn done(&self) -> usize;
    fn total(&self) -> usize;
    /// The outputs, one per generated motion.
    fn latents(self) -> Vec<Latents>;
}

/// A job whose guided steps split in their two branches, for a host that computes
/// the unconditional one elsewhere at the same time (the browser's second worker,
/// [`Salad::unconditional_velocity`]): [`SplitStep::pending`], then
/// [`SplitStep::conditional_velocity`] here while the other runs, then
/// [`SplitStep::guided_update`] with both. Each step equals [`Job::step`]'s.
pub trait SplitStep: Job {
    /// This step's latents `[B, T, 7, C]`, timestep and each row's latent frames;
    /// `None` when the job is done. A job of several windows starts the next one here.
    fn pending(&mut self, s: &Salad) -> Option<(Tensor<4>, usize, Vec<usize>)>;
    /// The conditional branch of the pending step (its cross-attention recorded for
    /// the heat map); `None` when the job is done.
    fn conditional_velocity(&mut self, s: &Salad) -> Option<Tensor<4>>;
    /// Guidance from both branches' velocities and the update: the step is done.
    fn guided_update(&mut self, vc: Tensor<4>, vu: Tensor<4>) -> Result<(), SaladError>;

    /// One step with the unconditional velocity `vu` computed elsewhere; a `vu` of
    /// the wrong shape is refused before anything runs.
    fn step_with_unconditional(&mut self, s: &Salad, vu: Tensor<4>) -> Result<(), SaladError> {
        let Some((z, ..)) = self.pending(s) else { return Ok(()) };
        check_velocity("unconditional", &vu, &z)?;
        match self.conditional_velocity(s) {
            Some(vc) => self.guided_update(vc, vu),
            None => Ok(()),
        }
    }
}

fn check_velocity(name: &str, v: &Tensor<4>, z: &Tensor<4>) -> Result<(), SaladError> {
    if v.dims() == z.dims() {
        return Ok(());
    }
    Err(SaladError::Argument(format!("the {name} velocity has shape {:?}, the latents {:?}", v.dims(), z.dims())))
}

/// Classifier-free guidance: `u + w (c − u)`.
pub(crate) fn guide(cond: Tensor<4>, uncond: Tensor<4>, w: f64) -> Tensor<4> {
    uncond.clone() + (cond - uncond) * w
}

/// The running cross-attention sum as a mean, or zeros if nothing was seen.
pub(crate) fn mean_heat(sum: Option<Tensor<2>>, count: usize, rows: usize, cols: usize, device: &Device) -> Tensor<2> {
    sum.map(|h| h / count.max(1) as f64).unwrap_or_else(|| Tensor::zeros([rows, cols], device))
}

/// Plain generation of a batch of prompts (one or more, lengths may differ):
/// both guidance branches of every prompt in one denoiser batch. Rows shorter
/// than the longest are padded; the padding is masked out of every attention,
/// so a motion does not depend on the others of its batch.
pub struct GenerateJob {
    ddim: Ddim,
    cond: Conditioning,
    guidance: f64,
    /// [B, T_max, 7, C]
    pub(crate) z: Tensor<4>,
    heat: HeatMap,
    tokens: Vec<Tokens>,
    /// Latent frames of each row.
    frames: Vec<usize>,
    next: usize,
}

impl Salad {
    /// Text features of a batch of tokenized prompts, padded to one length,
    /// with each row's latent frame count.
    pub(crate) fn conditioning(&self, prompts: Vec<Tokens>, frames: Vec<usize>) -> Result<Conditioning, SaladError> {
        let f = self.text.forward(prompts)?;
        Ok(Conditioning { text_lengths: f.lengths(), text: f.hidden, motion_lengths: frames })
    }

    /// A checked generation request as a job: tokenized, encoded, noised.
    pub fn start_generate(&self, r: &super::GenerateRequest) -> Result<GenerateJob, SaladError> {
        self.start_generate_batch(std::slice::from_ref(r))
    }

    /// Several requests as one batched job. They must share steps and
    /// guidance (one DDIM schedule for the batch); prompts, lengths and seeds
    /// may differ, and each motion equals its own single generation.
    pub fn start_generate_batch(&self, rs: &[super::GenerateRequest]) -> Result<GenerateJob, SaladError> {
        let first = rs.first().ok_or_else(|| SaladError::Argument("no generation requests".into()))?;
        for r in rs {
            self.check(r)?;
            if r.steps != first.steps || r.guidance != first.guidance {
                return Err(SaladError::Argument("a batch of generations must share steps and guidance".into()));
            }
        }
        let tokens = rs.iter().map(|r| self.text.tokenizer().encode(&r.prompt)).collect::<Result<Vec<_>, _>>()?;
        let frames: Vec<usize> = rs.iter().map(|r| r.frames / 4).collect();
        let t_max = *frames.iter().max().unwrap();
        let ddim = Ddim::new(self.schedule.clone(), first.steps).map_err(|e| SaladError::Argument(e.to_string()))?;
        let uncond = self.text.tokenizer().unconditional();
        let prompts = rs.iter().map(|_| uncond.clone()).chain(tokens.iter().cloned()).collect();
        let cond = self.conditioning(prompts, frames.iter().chain(&frames).copied().collect())?;
        let (c, device) = (self.vae.config.latent_dim, self.device());
        let z = rs.iter().zip(&frames).map(|(r, &t)| {
            let z = initial_noise(r.seed, t, c, &device);
            if t == t_max {
                z
            } else {
                Tensor::cat(vec![z, Tensor::zeros([1, t_max - t, 7, c], &device)], 1)
            }
        });
        let z = Tensor::cat(z.collect(), 0);
        Ok(GenerateJob {
            ddim,
            cond,
            guidance: first.guidance,
            z,
            heat: HeatMap::new(rs.len()),
            tokens,
            frames,
            next: 0,
        })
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

impl GenerateJob {
    /// The DDIM schedule and how many of its steps are done.
    pub fn schedule(&self) -> (&Ddim, usize) {
        (&self.ddim, self.next)
    }

    /// Undo the last step's progress by noising its result back up to the timestep
    /// it started from, with `noise` (RePaint's resampling): that step runs again.
    /// False (nothing changed) before the first step or after the last, clean one.
    pub(crate) fn step_back(&mut self, noise: Tensor<4>) -> bool {
        let Some(i) = self.next.checked_sub(1) else { return false };
        let t = self.ddim.timesteps[i];
        let Some(landed) = self.ddim.prev(t) else { return false };
        self.z = self.ddim.schedule.renoise(self.z.clone(), noise, landed, t);
        self.next = i;
        true
    }
}

impl SplitStep for GenerateJob {
    fn pending(&mut self, _: &Salad) -> Option<(Tensor<4>, usize, Vec<usize>)> {
        self.ddim.timesteps.get(self.next).map(|&t| (self.z.clone(), t, self.frames.clone()))
    }

    fn conditional_velocity(&mut self, s: &Salad) -> Option<Tensor<4>> {
        let &step = self.ddim.timesteps.get(self.next)?;
        let b = self.frames.len();
        Some(s.denoiser.forward_batch(self.z.clone(), &vec![step; b], &self.cond.narrow(b, b), &mut self.heat))
    }

    fn guided_update(&mut self, vc: Tensor<4>, vu: Tensor<4>) -> Result<(), SaladError> {
        let Some(&step) = self.ddim.timesteps.get(self.next) else { return Ok(()) };
        check_velocity("unconditional", &vu, &self.z)?;
        check_velocity("conditional", &vc, &self.z)?;
        self.z = self.ddim.step(guide(vc, vu, self.guidance), step, self.z.clone());
        self.next += 1;
        Ok(())
    }
}

impl Salad {
    /// The text side of the unconditional branch for rows of `frames` latent frames.
    pub fn unconditional(&self, frames: &[usize]) -> Result<Conditioning, SaladError> {
        let uncond = self.text.tokenizer().unconditional();
        self.conditioning(vec![uncond; frames.len()], frames.to_vec())
    }

    /// The unconditional branch of one guided step, alone: the velocity for latents `z`
    /// `[B, T, 7, C]` at timestep `t` with the empty prompt (`cond` from
    /// [`Salad::unconditional`]). Each row equals its row of the batched step's.
    pub fn unconditional_velocity(&self, z: Tensor<4>, t: usize, cond: &Conditioning) -> Result<Tensor<4>, SaladError> {
        let [b, frames, parts, c] = z.dims();
        let lat = self.vae.config.latent_dim;
        let longest = cond.motion_lengths.iter().copied().max().unwrap_or(0);
        if b != cond.motion_lengths.len() || parts != 7 || c != lat || frames != longest {
            return Err(SaladError::Argument(format!(
                "latents of shape [{b}, {frames}, {parts}, {c}] do not fit {} rows of at most {longest} frames × 7 × {lat}",
                cond.motion_lengths.len()
            )));
        }
        Ok(self.denoiser.forward_batch(z, &vec![t; b], cond, &mut crate::denoiser::attention::NoControl))
    }
}

impl Job for GenerateJob {
    fn step(&mut self, s: &Salad) {
        let Some(&step) = self.ddim.timesteps.get(self.next) else { return };
        let b = self.frames.len();
        let x = Tensor::cat(vec![self.z.clone(), self.z.clone()], 0);
        let v = s.denoiser.forward(x, &vec![step; 2 * b], &self.cond, &mut self.heat);
        let (vu, vc) = (v.clone().narrow(0, 0, b), v.narrow(0, b, b));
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
        let dev = self.z.device();
        let heat = self.heat.sum.map(|h| h / self.heat.count.max(1) as f64);
        let mut out = Vec::with_capacity(self.frames.len());
        for (i, (tokens, &t)) in self.tokens.into_iter().zip(&self.frames).enumerate() {
            let z = self.z.clone().narrow(0, i, 1).narrow(1, 0, t);
            let heat = match &heat {
                Some(h) => {
                    h.clone().narrow(0, i, 1).squeeze_dims::<2>(&[0]).narrow(0, 0, t * 7).narrow(1, 0, tokens.len())
                }
                None => Tensor::zeros([t * 7, tokens.len()], &dev),
            };
            out.push(Latents { z, heat, tokens });
        }
        out
    }
}
