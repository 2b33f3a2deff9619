//! Training the denoiser: v-prediction MSE over the valid latent frames,
//! captions dropped to the empty prompt with p = 0.1 (for guidance), AdamW
//! with warm-up and a step decay, checkpoints and resume.

use super::data::{frame_mask, sample_batch, text_batch, LatentClip, LengthBuckets};
use super::{Conditioning, Denoiser, DenoiserConfig, NoControl};
use crate::diffusion::NoiseSchedule;
use crate::text::cache::FeatureCache;
pub use crate::training::TrainError;
use crate::training::{io, CheckpointClock, RunLog};
use crate::vae::checkpoint::RngState;
use burn::module::Module;
use burn::optim::{AdamWConfig, GradientsParams, ModuleOptimizer};
use burn::store::ModuleRecord;
use burn::tensor::{Bytes, Device, Tensor, TensorData};
use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::time::Instant;

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct DenoiserTrainConfig {
    pub denoiser: DenoiserConfig,
    pub seed: u64,
    pub batch_size: usize,
    pub max_steps: usize,
    pub lr: f64,
    pub weight_decay: f32,
    pub warmup_steps: usize,
    /// ×`gamma` at this fraction of `max_steps` (the official 50k of its run).
    pub milestone: f64,
    pub gamma: f64,
    /// Probability of training a caption as the empty prompt.
    pub cond_drop: f64,
    pub checkpoint_minutes: f64,
    pub val_every: usize,
    pub log_every: usize,
    /// Batches are drawn from this many equal-sized length buckets.
    pub length_buckets: usize,
    /// A fresh run starts from these weights (new optimizer and schedule):
    /// fine-tuning, e.g. after the VAE beneath it was fine-tuned.
    #[serde(default)]
    pub init: Option<std::path::PathBuf>,
    /// Train with the hand-written forward and backward (`crate::backprop`)
    /// where the device is the CPU's flex; burn's autodiff elsewhere, or
    /// everywhere when false.
    #[serde(default = "yes")]
    pub hand_backward: bool,
    /// How the caller weighted the training clips ([`super::data::LatentClip::weight`]),
    /// recorded so that a run says how it drew its batches.
    #[serde(default)]
    pub balance: crate::data::balance::Balance,
}

fn yes() -> bool {
    true
}

impl Default for DenoiserTrainConfig {
    fn default() -> Self {
        DenoiserTrainConfig {
            denoiser: DenoiserConfig::web(),
            seed: 1234,
            batch_size: 32,
            max_steps: 50_000,
            lr: 5e-4,
            weight_decay: 1e-6,
            warmup_steps: 2000,
            milestone: 0.8,
            gamma: 0.1,
            cond_drop: 0.1,
            checkpoint_minutes: 5.0,
            val_every: 1000,
            log_every: 50,
            length_buckets: 8,
            init: None,
            hand_backward: true,
            balance: Default::default(),
        }
    }
}

impl DenoiserTrainConfig {
    pub fn lr_at(&self, step: usize) -> f64 {
        if step < self.warmup_steps {
            return self.lr * (step + 1) as f64 / self.warmup_steps as f64;
        }
        if step as f64 >= self.milestone * self.max_steps as f64 {
            self.lr * self.gamma
        } else {
            self.lr
        }
    }

    fn optimizer(&self) -> ModuleOptimizer {
        AdamWConfig::new().with_weight_decay(self.weight_decay).init()
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct State {
    step: usize,
    rng: RngState,
    denoiser: DenoiserConfig,
    best_val: Option<f64>,
    elapsed_s: f64,
}

/// One batch drawn for a step: noised latents, their v-prediction targets
/// (both zero past each length) and the conditioning.
struct Draw {
    x_t: Tensor<4>,
    target: Tensor<4>,
    steps: Vec<usize>,
    cond: Conditioning,
}

#[allow(clippy::too_many_arguments)] // the schedule and the batch's own parts
fn draw(
    schedule: &NoiseSchedule,
    cache: &FeatureCache,
    clips: &[LatentClip],
    buckets: &LengthBuckets,
    cfg: &DenoiserTrainConfig,
    rng: &mut ChaCha8Rng,
    device: &Device,
) -> Result<Draw, TrainError> {
    let c = cfg.denoiser.latent_dim;
    let batch = sample_batch(clips, buckets, cfg.batch_size, c, cfg.cond_drop, rng, device);
    let [b, t, _, _] = batch.z.dims();
    let mask = frame_mask(&batch.lengths, t, device);
    let eps: Vec<f32> = (0..b * t * 7 * c).map(|_| StandardNormal.sample(rng)).collect();
    let noise = Tensor::<4>::from_data(TensorData::new(eps, [b, t, 7, c]), device) * mask.clone();
    let steps: Vec<usize> = (0..b).map(|_| rng.random_range(0..schedule.num_steps())).collect();
    let x_t = schedule.add_noise(batch.z.clone(), noise.clone(), &steps);
    let target = schedule.velocity(batch.z, noise, &steps) * mask;
    let (text, text_lengths) =
        text_batch(cache, &batch.captions, device).map_err(|e| TrainError::Data(e.to_string()))?;
    let cond = Conditioning { text, text_lengths, motion_lengths: batch.lengths };
    Ok(Draw { x_t, target, steps, cond })
}

/// The v-prediction loss of one batch: mean squared error over valid frames.
fn loss(model: &Denoiser, d: Draw, latent_dim: usize, device: &Device) -> Tensor<1> {
    let t = d.x_t.dims()[1];
    let mask = frame_mask(&d.cond.motion_lengths, t, device);
    let pred = model.forward(d.x_t, &d.steps, &d.cond, &mut NoControl) * mask;
    let valid: usize = d.cond.motion_lengths.iter().sum::<usize>() * 7 * latent_dim;
    ((pred - d.target).powi_scalar(2).sum() / valid as f64).reshape([1])
}

/// Whether the step runs the hand-written forward and backward
/// (`crate::backprop`): on the CPU's flex device, unless turned off.
fn hand_written(cfg: &DenoiserTrainConfig, device: &Device) -> bool {
    cfg.hand_backward && device.is_autodiff() && *device == Device::flex()
}

/// One step's loss and gradients by the hand-written backward: the same
/// loss as [`loss`], the gradients on the inner (plain) device.
fn hand_written_step(model: &Denoiser, d: Draw, seed: u64) -> Result<(f64, GradientsParams), TrainError> {
    let frames = d.x_t.dims()[1];
    let (x, target, text) = (values_of(d.x_t)?, values_of(d.target)?, values_of(d.cond.text)?);
    let batch = crate::backprop::Batch {
        x: &x,
        target: &target,
        steps: &d.steps,
        text: &text,
        text_lengths: &d.cond.text_lengths,
        motion_lengths: &d.cond.motion_lengths,
        frames,
    };
    Ok(crate::backprop::loss_and_grads(model, &batch, seed, &Device::flex())?)
}

fn save(dir: &Path, model: &Denoiser, optim: &ModuleOptimizer, state: &State) -> Result<(), TrainError> {
    let tmp = dir.join("checkpoint.tmp");
    let cur = dir.join("checkpoint");
    let ckpt = |e: String| TrainError::Checkpoint { path: tmp.clone(), message: e };
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).map_err(io(&tmp))?;
    let record = model.clone().into_record().into_bytes().map_err(|e| ckpt(e.to_string()))?;
    std::fs::write(tmp.join("model.bpk"), &*record).map_err(io(&tmp))?;
    std::fs::write(tmp.join("optim.bpk"), &*optim.into_bytes().map_err(|e| ckpt(e.to_string()))?).map_err(io(&tmp))?;
    std::fs::write(tmp.join("state.json"), serde_json::to_vec_pretty(state).unwrap()).map_err(io(&tmp))?;
    let _ = std::fs::remove_dir_all(&cur);
    std::fs::rename(&tmp, &cur).map_err(io(&cur))?;
    let weights = dir.join("denoiser.bin");
    std::fs::write(&weights, model.valid().to_bytes(&state.denoiser)?).map_err(io(&weights))
}

fn values_of<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>, TrainError> {
    t.into_data().try_into_vec::<f32>().map_err(|e| TrainError::Data(format!("{e:?}")))
}

fn load(
    dir: &Path,
    cfg: &DenoiserTrainConfig,
    device: &Device,
) -> Result<Option<(Denoiser, ModuleOptimizer, State)>, TrainError> {
    let d = dir.join("checkpoint");
    if !d.join("state.json").exists() {
        return Ok(None);
    }
    let read = |n: &str| std::fs::read(d.join(n)).map_err(io(&d));
    let ckpt = |e: String| TrainError::Checkpoint { path: d.clone(), message: e };
    let state: State =
        serde_json::from_slice(&read("state.json")?).map_err(|e| ckpt(format!("corrupt state.json: {e}")))?;
    if state.denoiser != cfg.denoiser {
        return Err(TrainError::Config(format!(
            "the checkpoint's denoiser config {:?} differs from the requested {:?}",
            state.denoiser, cfg.denoiser
        )));
    }
    let record =
        ModuleRecord::from_bytes(Bytes::from_bytes_vec(read("model.bpk")?)).map_err(|e| ckpt(e.to_string()))?;
    let model = state.denoiser.init(device)?.try_load_record(record).map_err(|e| ckpt(e.to_string()))?;
    let optim =
        cfg.optimizer().from_bytes(Bytes::from_bytes_vec(read("optim.bpk")?)).map_err(|e| ckpt(e.to_string()))?;
    Ok(Some((model, optim, state)))
}

/// burn draws a parameter's initial values when it is first read: reading
/// them all here, in the module's order, makes a seed give the same initial
/// weights whichever step (hand-written or autodiff) reads them first.
fn materialized(model: Denoiser) -> Denoiser {
    struct Touch;
    impl burn::module::ModuleVisitor for Touch {
        fn visit_float<const D: usize>(&mut self, param: &burn::module::Param<Tensor<D>>) {
            let _ = param.val();
        }
    }
    model.visit(&mut Touch);
    model
}

/// What a caller sees of a run: every step's loss and each saved checkpoint
/// (e.g. to render sample motions from it).
pub trait TrainObserver {
    fn step(&mut self, _step: usize, _loss: f64) {}
    fn checkpoint(&mut self, _step: usize, _model: &Denoiser) -> Result<(), TrainError> {
        Ok(())
    }
}

/// Train on latent clips (from [`super::data::encode_clips`]) with cached
/// caption features. `device` must have autodiff. Writes `out_dir/checkpoint/`,
/// `denoiser.bin` (weights for shipping) and `log.jsonl`.
#[allow(clippy::too_many_arguments)] // the model, its data and the run's settings
pub fn train(
    device: &Device,
    cfg: &DenoiserTrainConfig,
    train: &[LatentClip],
    val: &[LatentClip],
    cache: &FeatureCache,
    out_dir: &Path,
    resume: bool,
    observer: &mut dyn TrainObserver,
) -> Result<f64, TrainError> {
    if train.is_empty() {
        return Err(TrainError::Config("no training clips".into()));
    }
    std::fs::create_dir_all(out_dir).map_err(io(out_dir))?;
    let schedule = NoiseSchedule::salad();
    let (train_buckets, val_buckets) =
        (LengthBuckets::new(train, cfg.length_buckets), LengthBuckets::new(val, cfg.length_buckets));
    let (mut model, mut optim, mut state) = match if resume { load(out_dir, cfg, device)? } else { None } {
        Some(l) => l,
        None => {
            device.seed(cfg.seed);
            let rng = RngState::of(&ChaCha8Rng::seed_from_u64(cfg.seed));
            let model = match &cfg.init {
                Some(path) => {
                    let bytes = std::fs::read(path).map_err(io(path))?;
                    let (m, c) = Denoiser::load_bytes(&bytes, device)
                        .map_err(|e| TrainError::Config(format!("{}: {e}", path.display())))?;
                    if c != cfg.denoiser {
                        return Err(TrainError::Config(format!(
                            "{}: its denoiser config {c:?} differs from the requested {:?}",
                            path.display(),
                            cfg.denoiser
                        )));
                    }
                    m
                }
                None => materialized(cfg.denoiser.init(device)?),
            };
            (
                model,
                cfg.optimizer(),
                State { step: 0, rng, denoiser: cfg.denoiser.clone(), best_val: None, elapsed_s: 0.0 },
            )
        }
    };
    device.seed(cfg.seed ^ state.step as u64);
    let mut rng = state
        .rng
        .restore()
        .map_err(|e| TrainError::Checkpoint { path: out_dir.join("checkpoint"), message: e.to_string() })?;
    let mut log = RunLog::open(out_dir, true)?;
    let (started, before) = (Instant::now(), state.elapsed_s);
    let (mut clock, mut sum, mut n) = (CheckpointClock::new(cfg.checkpoint_minutes), 0f64, 0usize);
    let mut last = f64::NAN;
    let hand = hand_written(cfg, device);
    while state.step < cfg.max_steps {
        let lr = cfg.lr_at(state.step);
        let d = draw(&schedule, cache, train, &train_buckets, cfg, &mut rng, device)?;
        let (v, grads) = if hand {
            // Dropout masks from the step, not the batch stream: both paths draw the same batches.
            let seed = cfg.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ state.step as u64;
            hand_written_step(&model, d, seed)?
        } else {
            let l = loss(&model, d, cfg.denoiser.latent_dim, device);
            (l.clone().into_scalar::<f32>() as f64, GradientsParams::from_grads(l.backward(), &model))
        };
        if !v.is_finite() {
            return Err(TrainError::Diverged { step: state.step, loss: v });
        }
        model = optim.step(lr, model, grads);
        state.step += 1;
        (sum, n) = (sum + v, n + 1);
        log.step();
        observer.step(state.step, v);
        if state.step % cfg.log_every.max(1) == 0 {
            last = sum / n as f64;
            log.train(serde_json::json!({"step": state.step, "lr": lr, "loss": last}))?;
            (sum, n) = (0.0, 0);
        }
        let done = state.step == cfg.max_steps;
        if (cfg.val_every > 0 && state.step % cfg.val_every == 0 || done) && !val.is_empty() {
            // A fixed-seed validation loss: the same batches every time.
            let mut vr = ChaCha8Rng::seed_from_u64(99);
            let valid = model.valid();
            let vdev = valid.input1.weight.device();
            let vals: Vec<f64> = (0..8)
                .map(|_| {
                    let d = draw(&schedule, cache, val, &val_buckets, cfg, &mut vr, &vdev)?;
                    Ok::<_, TrainError>(loss(&valid, d, cfg.denoiser.latent_dim, &vdev).into_scalar::<f32>() as f64)
                })
                .collect::<Result<_, _>>()?;
            let vloss = vals.iter().sum::<f64>() / vals.len() as f64;
            log.val(serde_json::json!({"step": state.step, "loss": vloss}))?;
            state.best_val = Some(state.best_val.map_or(vloss, |b: f64| b.min(vloss)));
        }
        if done || clock.due() {
            state.rng = RngState::of(&rng);
            state.elapsed_s = before + started.elapsed().as_secs_f64();
            save(out_dir, &model, &optim, &state)?;
            observer.checkpoint(state.step, &model.valid())?;
            clock.restart();
        }
    }
    Ok(if n > 0 { sum / n as f64 } else { last })
}
