//! Training the VAE (`VAETrainer.train` of `models/vae/trainer.py`), native
//! only, in the shared loop of [`crate::training`].
//!
//! Random 64-frame windows of z-normalised clips, the loss of [`super::loss`],
//! AdamW (lr 2e-4, betas (0.9, 0.99), no weight decay), linear warm-up, step
//! decay, validation MPJPE ([`super::eval`]).

use std::fs;
use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::optim::{AdamWConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};
use rand::rngs::ChaCha8Rng;
use rand::RngExt;
use serde::{Deserialize, Serialize};

use super::eval::{validate, ValStats};
use super::loss::{vae_loss, LossValues, LossWeights};
use super::{Vae, VaeConfig};
use crate::motion::normalize::Normalizer;
use crate::motion::Features;
use crate::training::{io, LoopConfig, LrSchedule, Run, Task, Terms, TrainError, Validation};

const JOINTS: usize = 22;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TrainConfig {
    pub vae: VaeConfig,
    pub loss: LossWeights,
    pub seed: u64,
    /// Clips per step (the official 256 on a GPU; 64 keeps a CPU step short).
    pub batch_size: usize,
    /// Frames per training window (official 64; a multiple of 4).
    pub window: usize,
    pub max_steps: usize,
    pub lr: f64,
    pub beta1: f32,
    pub beta2: f32,
    pub weight_decay: f32,
    /// Linear warm-up from lr / warmup to lr over this many steps.
    pub warmup_steps: usize,
    /// Step decays at these fractions of `max_steps`. The official run decays
    /// at iterations 150k and 250k; 0.6 and 0.85 place the decays at the
    /// same late stages of a shorter budget.
    pub milestones: Vec<f64>,
    /// Decay factor at each milestone (official `gamma` = 0.05).
    pub gamma: f64,
    pub checkpoint_minutes: f64,
    /// Validation every this many steps (and at the end; 0: only at the end).
    pub val_every: usize,
    /// Validate on at most this many clips (the first ones; `None`: all).
    pub val_max_clips: Option<usize>,
    /// Averaging interval of the training curve in the log.
    pub log_every: usize,
    /// A fresh run starts from these weights ([`Vae::load_weights`]) with a
    /// new optimizer and schedule: fine-tuning a trained VAE.
    pub init: Option<PathBuf>,
    /// How the caller weighted the training clips, recorded in `train_config.json`.
    pub balance: crate::data::balance::Balance,
    /// The weight of each training clip (from `balance`; None draws windows
    /// uniformly). Not written out: the command computes it again on resume.
    #[serde(skip)]
    pub clip_weights: Option<Vec<f64>>,
    /// Train with the hand-written forward and backward (`crate::backprop::vae`)
    /// where the device is the CPU's flex; burn's autodiff elsewhere, or when off.
    pub hand_backward: bool,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            vae: VaeConfig::paper(),
            loss: LossWeights::default(),
            seed: 1234,
            batch_size: 64,
            window: 64,
            max_steps: 100_000,
            lr: 2e-4,
            beta1: 0.9,
            beta2: 0.99,
            weight_decay: 0.0,
            warmup_steps: 2000,
            milestones: vec![0.6, 0.85],
            gamma: 0.05,
            checkpoint_minutes: 5.0,
            val_every: 2000,
            val_max_clips: None,
            log_every: 50,
            init: None,
            balance: Default::default(),
            clip_weights: None,
            hand_backward: true,
        }
    }
}

impl TrainConfig {
    pub fn schedule(&self) -> LrSchedule {
        LrSchedule {
            lr: self.lr,
            warmup_steps: self.warmup_steps,
            milestones: self.milestones.clone(),
            gamma: self.gamma,
            max_steps: self.max_steps,
        }
    }

    /// Learning rate of (0-based) step `step`.
    pub fn lr_at(&self, step: usize) -> f64 {
        self.schedule().at(step)
    }

    pub fn optimizer(&self) -> ModuleOptimizer {
        AdamWConfig::new()
            .with_beta_1(self.beta1)
            .with_beta_2(self.beta2)
            .with_epsilon(1e-8) // torch's default
            .with_weight_decay(self.weight_decay)
            .init()
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrainReport {
    pub steps: usize,
    /// Step the run resumed from, if it did.
    pub resumed_from: Option<usize>,
    /// Mean training loss terms over the last logging interval.
    pub last_train: LossValues,
    pub last_val: Option<ValStats>,
    pub best_mpjpe_mm: Option<f64>,
    pub skipped_train_clips: usize,
    pub skipped_val_clips: usize,
    pub elapsed_s: f64,
    /// The weights file for shipping ([`Vae::load_weights`]).
    pub weights: PathBuf,
}

/// Draws random windows uniformly over all (clip, start frame) pairs, or,
/// with clip weights, a clip by its weight and then a start in it uniformly.
pub struct WindowSampler<'a> {
    clips: Vec<&'a Features>,
    /// `cum[i]`: number of windows in clips before i.
    cum: Vec<usize>,
    /// Running sums of the kept clips' weights, when weighted.
    weights: Option<Vec<f64>>,
    window: usize,
}

impl<'a> WindowSampler<'a> {
    /// Keeps the clips of at least `window` frames; also returns how many were dropped.
    pub fn new(clips: &'a [Features], window: usize) -> (Self, usize) {
        let kept: Vec<&Features> = clips.iter().filter(|c| c.frames() >= window).collect();
        let skipped = clips.len() - kept.len();
        let mut cum = vec![0];
        for c in &kept {
            cum.push(cum.last().unwrap() + c.frames() - window + 1);
        }
        (WindowSampler { clips: kept, cum, weights: None, window }, skipped)
    }

    /// As [`WindowSampler::new`], each clip drawn in proportion to its weight
    /// (`weights[i]` for `clips[i]`; see [`crate::data::balance`]).
    pub fn weighted(clips: &'a [Features], window: usize, weights: &[f64]) -> Result<(Self, usize), TrainError> {
        if weights.len() != clips.len() {
            return Err(TrainError::Config(format!("{} clip weights for {} clips", weights.len(), clips.len())));
        }
        let (mut s, skipped) = Self::new(clips, window);
        let kept = clips.iter().zip(weights).filter(|(c, _)| c.frames() >= window).map(|(_, &w)| w);
        let sums = crate::data::balance::running_sums(kept);
        if sums.last().is_none_or(|&t| t <= 0.0) {
            return Err(TrainError::Config("every clip weight is zero".into()));
        }
        s.weights = Some(sums);
        Ok((s, skipped))
    }

    pub fn is_empty(&self) -> bool {
        self.clips.is_empty()
    }

    /// `batch` normalised windows, `[batch, window, dim]` row-major.
    pub fn batch(&self, rng: &mut ChaCha8Rng, batch: usize, norm: &Normalizer) -> Vec<f32> {
        let dim = norm.dim();
        let mut out = Vec::with_capacity(batch * self.window * dim);
        for _ in 0..batch {
            let (i, start) = match &self.weights {
                None => {
                    let k = rng.random_range(0..*self.cum.last().unwrap());
                    let i = self.cum.partition_point(|&c| c <= k) - 1;
                    (i, k - self.cum[i])
                }
                Some(sums) => {
                    let i = crate::data::balance::first_past(sums, rng.random::<f64>());
                    (i, rng.random_range(0..=self.clips[i].frames() - self.window))
                }
            };
            let rows = &self.clips[i].data[start * dim..(start + self.window) * dim];
            out.extend(
                rows.chunks(dim).flat_map(|r| r.iter().zip(&norm.mean).zip(&norm.std).map(|((v, m), s)| (v - m) / s)),
            );
        }
        out
    }
}

/// The loss terms and gradients of the normalised batch `x`.
pub fn loss_and_grads(
    model: &Vae,
    x: Tensor<3>,
    rng: &mut ChaCha8Rng,
    weights: &LossWeights,
) -> Result<(LossValues, GradientsParams), TrainError> {
    let out = model.forward(x.clone(), rng)?;
    let loss = vae_loss(&out, x, weights, JOINTS);
    let values = loss.values();
    Ok((values, GradientsParams::from_grads(loss.total.backward(), model)))
}

/// Optimisation step `step` on the normalised batch `x`; returns the loss terms.
pub fn train_step(
    model: Vae,
    optim: &mut ModuleOptimizer,
    x: Tensor<3>,
    rng: &mut ChaCha8Rng,
    weights: &LossWeights,
    (lr, step): (f64, usize),
) -> Result<(Vae, LossValues), TrainError> {
    let (values, grads) = loss_and_grads(&model, x, rng, weights)?;
    if !values.total.is_finite() {
        return Err(TrainError::Diverged { step, loss: values.total as f64 });
    }
    Ok((optim.step(lr, model, grads), values))
}

impl Terms for LossValues {
    fn total(&self) -> f64 {
        self.total as f64
    }
    fn add(&mut self, other: &Self) {
        LossValues::add(self, other);
    }
    fn scaled(&self, s: f64) -> Self {
        LossValues::scaled(self, s as f32)
    }
    fn describe(&self) -> String {
        format!("loss {:.4} rec {:.4} kl {:.3}", self.total, self.recon, self.kl)
    }
}

/// The VAE's part of a run: random windows, the VAE loss, validation MPJPE.
struct VaeTask<'a> {
    cfg: &'a TrainConfig,
    sampler: WindowSampler<'a>,
    val_clips: Vec<&'a Features>,
    normalizer: &'a Normalizer,
    last_val: Option<ValStats>,
    /// Steps by `crate::backprop::vae` (see [`TrainConfig::hand_backward`]).
    hand: bool,
}

impl Task for VaeTask<'_> {
    type Model = Vae;
    type Loss = LossValues;

    fn name(&self) -> &'static str {
        "VAE"
    }

    fn loop_config(&self) -> LoopConfig {
        let c = self.cfg;
        LoopConfig {
            seed: c.seed,
            max_steps: c.max_steps,
            log_every: c.log_every,
            val_every: c.val_every,
            checkpoint_minutes: c.checkpoint_minutes,
        }
    }

    fn schedule(&self) -> LrSchedule {
        self.cfg.schedule()
    }

    fn optimizer(&self) -> ModuleOptimizer {
        self.cfg.optimizer()
    }

    fn model_config(&self) -> serde_json::Value {
        serde_json::to_value(&self.cfg.vae).expect("a VAE config serialises")
    }

    fn train_config(&self) -> serde_json::Value {
        serde_json::to_value(self.cfg).expect("a train config serialises")
    }

    fn new_model(&self, device: &Device) -> Result<Vae, TrainError> {
        Ok(Vae::new(&self.cfg.vae, device)?)
    }

    fn initial_model(&self, device: &Device) -> Result<Vae, TrainError> {
        let Some(path) = &self.cfg.init else { return self.new_model(device) };
        let m = Vae::load_weights(path, device)?;
        if m.config != self.cfg.vae {
            return Err(TrainError::Config(format!(
                "{}: its VAE config {:?} differs from the requested {:?}",
                path.display(),
                m.config,
                self.cfg.vae
            )));
        }
        Ok(m)
    }

    fn step(
        &mut self,
        model: &Vae,
        _step: usize,
        rng: &mut ChaCha8Rng,
        device: &Device,
    ) -> Result<(LossValues, GradientsParams), TrainError> {
        let (b, w, dim) = (self.cfg.batch_size, self.cfg.window, self.normalizer.dim());
        let x = self.sampler.batch(rng, b, self.normalizer);
        if self.hand {
            // The posterior noise as `Vae::sample` draws it, then the dropout seed.
            let n = b * (w / super::TIME_DOWNSAMPLE) * model.body_parts() * model.config.latent_dim;
            let eps = super::model::posterior_noise(n, rng);
            let batch =
                crate::backprop::vae::VaeBatch { x: &x, batch: b, frames: w, eps: &eps, dropout_seed: rng.random() };
            return Ok(crate::backprop::vae::loss_and_grads(model, &batch, &self.cfg.loss, JOINTS, &Device::flex())?);
        }
        loss_and_grads(model, Tensor::from_data(TensorData::new(x, [b, w, dim]), device), rng, &self.cfg.loss)
    }

    fn validate(&mut self, model: &Vae) -> Result<Option<Validation>, TrainError> {
        if self.val_clips.is_empty() {
            return Ok(None);
        }
        let stats = validate(model, &self.val_clips, self.normalizer, &self.cfg.loss)?;
        let summary = format!("validation MPJPE {:.2} mm, loss {:.4}", stats.mpjpe_mm, stats.loss.total);
        let fields = serde_json::json!({ "val": stats });
        self.last_val = Some(stats);
        Ok(Some(Validation { fields, score: stats.mpjpe_mm, summary }))
    }

    fn best(&mut self, model: &Vae, dir: &Path) -> Result<(), TrainError> {
        Ok(model.save_weights(&dir.join("vae_best.safetensors"))?)
    }

    fn checkpointed(&mut self, model: &Vae, dir: &Path) -> Result<(), TrainError> {
        Ok(model.save_weights(&dir.join("vae.safetensors"))?)
    }
}

/// [`train_on`] on the CPU (burn's Flex backend with autodiff), unobserved.
pub fn train(cfg: &TrainConfig, data: VaeData<'_>, out_dir: &Path, resume: bool) -> Result<TrainReport, TrainError> {
    train_on(&Device::flex().autodiff(), cfg, data, Run::new(out_dir).resume(resume))
}

/// The clips a VAE trains and validates on: RAW (unnormalised) 263-dim
/// features at 20 fps, and the normaliser of the training split.
#[derive(Clone, Copy)]
pub struct VaeData<'a> {
    pub train: &'a [Features],
    pub val: &'a [Features],
    pub normalizer: &'a Normalizer,
}

/// Trains a VAE in the shared loop ([`crate::training::run`]). Clips shorter
/// than the window are skipped (counted in the report). On resume the VAE
/// config must be the checkpoint's; the rest of `cfg` may change (a larger
/// `max_steps` extends a run; milestones then move with it). `device` must
/// have autodiff (`Device::flex().autodiff()`).
///
/// Writes to `run.dir`: `checkpoint/`, `log.jsonl` (train rows carry the
/// loss terms `{total,recon,pos,vel,kl,heading}`, val rows
/// `{"val":{mpjpe_mm,loss,clips,frames}}`), `vae.safetensors` (weights for shipping,
/// at every checkpoint), `vae_best.safetensors` (those of the lowest validation
/// MPJPE) and `train_config.json`.
pub fn train_on(
    device: &Device,
    cfg: &TrainConfig,
    data: VaeData<'_>,
    run: Run<'_, Vae>,
) -> Result<TrainReport, TrainError> {
    let VaeData { train, val, normalizer } = data;
    if !cfg.window.is_multiple_of(super::TIME_DOWNSAMPLE) || cfg.window == 0 || cfg.batch_size == 0 {
        let m = format!("window {} must be a positive multiple of 4, batch size positive", cfg.window);
        return Err(TrainError::Config(m));
    }
    if normalizer.dim() != 12 * JOINTS - 1 {
        return Err(TrainError::Config(format!("the normalizer has {} channels, expected 263", normalizer.dim())));
    }
    if let Some(c) = train.iter().chain(val).find(|c| c.dim != normalizer.dim()) {
        return Err(TrainError::Config(format!("a clip has {} channels, expected {}", c.dim, normalizer.dim())));
    }
    let (sampler, skipped_train) = match &cfg.clip_weights {
        None => WindowSampler::new(train, cfg.window),
        Some(w) => WindowSampler::weighted(train, cfg.window, w)?,
    };
    if sampler.is_empty() {
        return Err(TrainError::Config(format!("no training clip has {} frames or more", cfg.window)));
    }
    let val_kept: Vec<&Features> = val.iter().filter(|c| c.frames() >= cfg.window).collect();
    let skipped_val = val.len() - val_kept.len();
    let val_clips: Vec<&Features> = val_kept.into_iter().take(cfg.val_max_clips.unwrap_or(usize::MAX)).collect();
    if skipped_train + skipped_val > 0 {
        eprintln!(
            "warning: skipped {skipped_train} training and {skipped_val} validation clips shorter than {} frames",
            cfg.window
        );
    }
    let out_dir = run.dir.clone();
    fs::create_dir_all(&out_dir).map_err(io(&out_dir))?;
    let cfg_path = out_dir.join("train_config.json");
    let cfg_json = serde_json::to_vec_pretty(cfg).expect("a train config serialises");
    fs::write(&cfg_path, cfg_json).map_err(io(&cfg_path))?;

    let hand = cfg.hand_backward && device.is_autodiff() && *device == Device::flex();
    let mut task = VaeTask { cfg, sampler, val_clips, normalizer, last_val: None, hand };
    let (model, summary) = crate::training::run(&mut task, device, run)?;
    let weights = out_dir.join("vae.safetensors");
    if !weights.exists() {
        // Resumed a finished run: still leave a weights file.
        model.valid().save_weights(&weights)?;
    }
    Ok(TrainReport {
        steps: summary.steps,
        resumed_from: summary.resumed_from,
        last_train: summary.last_train,
        last_val: task.last_val,
        best_mpjpe_mm: summary.best_val,
        skipped_train_clips: skipped_train,
        skipped_val_clips: skipped_val,
        elapsed_s: summary.elapsed_s,
        weights,
    })
}
