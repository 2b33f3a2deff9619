//! Training loop of the VAE (`VAETrainer.train` of `models/vae/trainer.py`),
//! native only.
//!
//! Random 64-frame windows of z-normalised clips, the loss of [`super::loss`],
//! AdamW (lr 2e-4, betas (0.9, 0.99), no weight decay), linear warm-up, step
//! decay; checkpoints every few minutes ([`super::checkpoint`]), validation
//! MPJPE ([`super::eval`]) and a JSON-lines log of the curves.

use std::fs;
use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::module::Module;
use burn::optim::{AdamWConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};
use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};
use serde::{Deserialize, Serialize};

use super::checkpoint::{self, RngState, TrainState};
use super::eval::{validate, ValStats};
use super::loss::{vae_loss, LossValues, LossWeights};
use super::{Vae, VaeConfig};
use crate::motion::normalize::Normalizer;
use crate::motion::Features;
use crate::training::{io, CheckpointClock, RunLog, TrainError};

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
        }
    }
}

impl TrainConfig {
    /// Learning rate of (0-based) step `step`.
    pub fn lr_at(&self, step: usize) -> f64 {
        if step < self.warmup_steps {
            return self.lr * (step + 1) as f64 / self.warmup_steps as f64;
        }
        let passed = self.milestones.iter().filter(|&&m| step as f64 >= m * self.max_steps as f64).count();
        self.lr * self.gamma.powi(passed as i32)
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

/// Optimisation step `step` on the normalised batch `x`; returns the loss terms.
pub fn train_step(
    model: Vae,
    optim: &mut ModuleOptimizer,
    x: Tensor<3>,
    rng: &mut ChaCha8Rng,
    weights: &LossWeights,
    (lr, step): (f64, usize),
) -> Result<(Vae, LossValues), TrainError> {
    let out = model.forward(x.clone(), rng)?;
    let loss = vae_loss(&out, x, weights, JOINTS);
    let values = loss.values();
    if !values.total.is_finite() {
        return Err(TrainError::Diverged { step, loss: values.total as f64 });
    }
    let grads = GradientsParams::from_grads(loss.total.backward(), &model);
    Ok((optim.step(lr, model, grads), values))
}

/// [`train_on`] on the CPU (burn's Flex backend with autodiff).
pub fn train(
    cfg: &TrainConfig,
    train: &[Features],
    val: &[Features],
    normalizer: &Normalizer,
    out_dir: &Path,
    resume: bool,
) -> Result<TrainReport, TrainError> {
    train_on(&Device::flex().autodiff(), cfg, train, val, normalizer, out_dir, resume)
}

/// Trains a VAE on RAW (unnormalised) 263-dim clips at 20 fps. Clips shorter
/// than the window are skipped (counted in the report). With `resume`, goes
/// on from `out_dir/checkpoint` when there is one (else starts afresh); the
/// VAE config must be the checkpoint's, the rest of `cfg` may change (a
/// larger `max_steps` extends a run; milestones then move with it).
/// `device` must have autodiff (`Device::flex().autodiff()`).
///
/// Writes to `out_dir`: `checkpoint/` (see [`super::checkpoint`]), `vae.bin`
/// (weights for shipping, at every checkpoint), `vae_best.bin` (weights of
/// the lowest validation MPJPE), `log.jsonl` (one JSON object per line:
/// `{"kind":"train","step","lr","steps_per_s","loss":{total,recon,pos,vel,kl}}`
/// every `log_every` steps, `{"kind":"val","step","val":{mpjpe_mm,loss,clips,frames}}`
/// at every validation), `train_config.json`.
pub fn train_on(
    device: &Device,
    cfg: &TrainConfig,
    train: &[Features],
    val: &[Features],
    normalizer: &Normalizer,
    out_dir: &Path,
    resume: bool,
) -> Result<TrainReport, TrainError> {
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
    fs::create_dir_all(out_dir).map_err(io(out_dir))?;
    let cfg_json = serde_json::to_value(cfg).expect("a train config serialises");
    let cfg_path = out_dir.join("train_config.json");
    fs::write(&cfg_path, serde_json::to_vec_pretty(&cfg_json).unwrap()).map_err(io(&cfg_path))?;

    // Fresh start or resume.
    let loaded = if resume { checkpoint::load(out_dir, cfg.optimizer(), device)? } else { None };
    let (mut model, mut optim, mut state) = match loaded {
        Some(l) => {
            if l.state.vae != cfg.vae {
                return Err(TrainError::Config(format!(
                    "the checkpoint's VAE config {:?} differs from the requested {:?}",
                    l.state.vae, cfg.vae
                )));
            }
            (l.model, l.optim, l.state)
        }
        None => {
            device.seed(cfg.seed);
            let model = match &cfg.init {
                Some(path) => {
                    let m = Vae::load_weights(path, device)?;
                    if m.config != cfg.vae {
                        return Err(TrainError::Config(format!(
                            "{}: its VAE config {:?} differs from the requested {:?}",
                            path.display(),
                            m.config,
                            cfg.vae
                        )));
                    }
                    m
                }
                None => Vae::new(&cfg.vae, device)?,
            };
            let rng = RngState::of(&ChaCha8Rng::seed_from_u64(cfg.seed));
            let state = TrainState {
                step: 0,
                rng,
                vae: cfg.vae.clone(),
                train_config: cfg_json.clone(),
                best_mpjpe_mm: None,
                elapsed_s: 0.0,
            };
            (model, cfg.optimizer(), state)
        }
    };
    let resumed_from = (state.step > 0).then_some(state.step);
    state.train_config = cfg_json;
    let mut rng = state.rng.restore().map_err(|e| TrainError::Checkpoint {
        path: out_dir.join("checkpoint"),
        message: format!("bad RNG position {:?}: {e}", state.rng.word_pos),
    })?;
    // Dropout masks come from the backend's generator, which cannot be saved: reseed it per run.
    device.seed(cfg.seed ^ (state.step as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));

    let mut log = RunLog::open(out_dir, true)?;
    let weights_path = out_dir.join("vae.bin");
    let started = Instant::now();
    let elapsed_before = state.elapsed_s;
    let mut clock = CheckpointClock::new(cfg.checkpoint_minutes);
    let (mut sum, mut n_sum) = (LossValues::default(), 0usize);
    let mut last_train = LossValues::default();
    let mut last_val = None;

    #[cfg(feature = "cli")]
    let bar = progress_bar(cfg.max_steps, state.step);

    while state.step < cfg.max_steps {
        let lr = cfg.lr_at(state.step);
        let data = sampler.batch(&mut rng, cfg.batch_size, normalizer);
        let x = Tensor::from_data(TensorData::new(data, [cfg.batch_size, cfg.window, normalizer.dim()]), device);
        let (m, v) = train_step(model, &mut optim, x, &mut rng, &cfg.loss, (lr, state.step))?;
        model = m;
        state.step += 1;
        sum.add(&v);
        n_sum += 1;
        log.step();
        #[cfg(feature = "cli")]
        {
            bar.set_position(state.step as u64);
            bar.set_message(format!("loss {:.4} rec {:.4} kl {:.3}", v.total, v.recon, v.kl));
        }
        if state.step % cfg.log_every.max(1) == 0 || state.step == cfg.max_steps {
            last_train = sum.scaled(1.0 / n_sum as f32);
            log.train(serde_json::json!({"step": state.step, "lr": lr, "loss": last_train}))?;
            (sum, n_sum) = (LossValues::default(), 0);
        }
        let done = state.step == cfg.max_steps;
        let val_now = cfg.val_every > 0 && state.step % cfg.val_every == 0;
        if (val_now || done) && !val_clips.is_empty() {
            let stats = validate(&model.valid(), &val_clips, normalizer, &cfg.loss)?;
            #[cfg(feature = "cli")]
            bar.println(format!(
                "step {}: validation MPJPE {:.2} mm, loss {:.4}",
                state.step, stats.mpjpe_mm, stats.loss.total
            ));
            log.val(serde_json::json!({"step": state.step, "val": stats}))?;
            if state.best_mpjpe_mm.is_none_or(|b| stats.mpjpe_mm < b) {
                state.best_mpjpe_mm = Some(stats.mpjpe_mm);
                model.valid().save_weights(&out_dir.join("vae_best.bin"))?;
            }
            last_val = Some(stats);
        }
        if done || clock.due() {
            state.rng = RngState::of(&rng);
            state.elapsed_s = elapsed_before + started.elapsed().as_secs_f64();
            checkpoint::save(out_dir, &model, &optim, &state)?;
            model.valid().save_weights(&weights_path)?;
            clock.restart();
        }
    }
    #[cfg(feature = "cli")]
    bar.finish();
    if !weights_path.exists() {
        // Resumed a finished run: still leave a weights file.
        model.valid().save_weights(&weights_path)?;
    }
    Ok(TrainReport {
        steps: state.step,
        resumed_from,
        last_train,
        last_val,
        best_mpjpe_mm: state.best_mpjpe_mm,
        skipped_train_clips: skipped_train,
        skipped_val_clips: skipped_val,
        elapsed_s: elapsed_before + started.elapsed().as_secs_f64(),
        weights: weights_path,
    })
}

#[cfg(feature = "cli")]
fn progress_bar(total: usize, at: usize) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(total as u64);
    let style = indicatif::ProgressStyle::with_template("{bar:30} {pos}/{len} {per_sec} {msg} [{elapsed}<{eta}]")
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar());
    bar.set_style(style);
    bar.set_position(at as u64);
    bar.reset_eta();
    bar
}
