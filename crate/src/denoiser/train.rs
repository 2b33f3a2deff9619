//! Training the denoiser: v-prediction MSE over the valid latent frames,
//! captions dropped to the empty prompt with p = 0.1 (for guidance), AdamW
//! with warm-up and a step decay, checkpoints and resume.

use super::data::{frame_mask, sample_batch, text_batch, LatentClip, LengthBuckets};
use super::{Conditioning, Denoiser, DenoiserConfig, NoControl};
use crate::diffusion::NoiseSchedule;
use crate::text::cache::FeatureCache;
use crate::vae::checkpoint::RngState;
use burn::module::Module;
use burn::optim::{AdamWConfig, GradientsParams, ModuleOptimizer};
use burn::store::ModuleRecord;
use burn::tensor::{Bytes, Device, Tensor, TensorData};
use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use std::io::Write;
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

/// The v-prediction loss of one batch: mean squared error over valid frames.
#[allow(clippy::too_many_arguments)] // the model, the schedule and the batch's own parts
fn loss(
    model: &Denoiser,
    schedule: &NoiseSchedule,
    cache: &FeatureCache,
    clips: &[LatentClip],
    buckets: &LengthBuckets,
    cfg: &DenoiserTrainConfig,
    rng: &mut ChaCha8Rng,
    device: &Device,
) -> Result<Tensor<1>, String> {
    let c = cfg.denoiser.latent_dim;
    let batch = sample_batch(clips, buckets, cfg.batch_size, c, cfg.cond_drop, rng, device);
    let [b, t, _, _] = batch.z.dims();
    let mask = frame_mask(&batch.lengths, t, device);
    let eps: Vec<f32> = (0..b * t * 7 * c).map(|_| StandardNormal.sample(rng)).collect();
    let noise = Tensor::<4>::from_data(TensorData::new(eps, [b, t, 7, c]), device) * mask.clone();
    let steps: Vec<usize> = (0..b).map(|_| rng.random_range(0..schedule.num_steps())).collect();
    let x_t = schedule.add_noise(batch.z.clone(), noise.clone(), &steps);
    let target = schedule.velocity(batch.z, noise, &steps);
    let (text, text_lengths) = text_batch(cache, &batch.captions, device)?;
    let cond = Conditioning { text, text_lengths, motion_lengths: batch.lengths.clone() };
    let pred = model.forward(x_t, &steps, &cond, &mut NoControl) * mask.clone();
    let valid: usize = batch.lengths.iter().sum::<usize>() * 7 * c;
    Ok(((pred - target * mask).powi_scalar(2).sum() / valid as f64).reshape([1]))
}

fn save(dir: &Path, model: &Denoiser, optim: &ModuleOptimizer, state: &State) -> Result<(), String> {
    let tmp = dir.join("checkpoint.tmp");
    let cur = dir.join("checkpoint");
    let io = |e: std::io::Error| format!("{}: {e}", tmp.display());
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).map_err(io)?;
    std::fs::write(tmp.join("model.bpk"), &*model.clone().into_record().into_bytes().map_err(|e| e.to_string())?)
        .map_err(io)?;
    std::fs::write(tmp.join("optim.bpk"), &*optim.into_bytes().map_err(|e| e.to_string())?).map_err(io)?;
    std::fs::write(tmp.join("state.json"), serde_json::to_vec_pretty(state).unwrap()).map_err(io)?;
    let _ = std::fs::remove_dir_all(&cur);
    std::fs::rename(&tmp, &cur).map_err(io)?;
    std::fs::write(dir.join("denoiser.bin"), model.valid().to_bytes(&state.denoiser)?).map_err(io)
}

fn load(
    dir: &Path,
    cfg: &DenoiserTrainConfig,
    device: &Device,
) -> Result<Option<(Denoiser, ModuleOptimizer, State)>, String> {
    let d = dir.join("checkpoint");
    if !d.join("state.json").exists() {
        return Ok(None);
    }
    let read = |n: &str| std::fs::read(d.join(n)).map_err(|e| format!("{}: {e}", d.join(n).display()));
    let state: State =
        serde_json::from_slice(&read("state.json")?).map_err(|e| format!("corrupt checkpoint state: {e}"))?;
    if state.denoiser != cfg.denoiser {
        return Err(format!(
            "the checkpoint's denoiser config {:?} differs from the requested {:?}",
            state.denoiser, cfg.denoiser
        ));
    }
    let record = ModuleRecord::from_bytes(Bytes::from_bytes_vec(read("model.bpk")?)).map_err(|e| e.to_string())?;
    let model = state.denoiser.init(device)?.try_load_record(record).map_err(|e| e.to_string())?;
    let optim = cfg.optimizer().from_bytes(Bytes::from_bytes_vec(read("optim.bpk")?)).map_err(|e| e.to_string())?;
    Ok(Some((model, optim, state)))
}

/// What a caller sees of a run: every step's loss and each saved checkpoint
/// (e.g. to render sample motions from it).
pub trait TrainObserver {
    fn step(&mut self, _step: usize, _loss: f64) {}
    fn checkpoint(&mut self, _step: usize, _model: &Denoiser) -> Result<(), String> {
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
) -> Result<f64, String> {
    if train.is_empty() {
        return Err("no training clips".into());
    }
    std::fs::create_dir_all(out_dir).map_err(|e| format!("{}: {e}", out_dir.display()))?;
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
                    let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
                    let (m, c) =
                        Denoiser::load_bytes(&bytes, device).map_err(|e| format!("{}: {e}", path.display()))?;
                    if c != cfg.denoiser {
                        return Err(format!(
                            "{}: its denoiser config {c:?} differs from the requested {:?}",
                            path.display(),
                            cfg.denoiser
                        ));
                    }
                    m
                }
                None => cfg.denoiser.init(device)?,
            };
            (
                model,
                cfg.optimizer(),
                State { step: 0, rng, denoiser: cfg.denoiser.clone(), best_val: None, elapsed_s: 0.0 },
            )
        }
    };
    device.seed(cfg.seed ^ state.step as u64);
    let mut rng = state.rng.restore()?;
    let mut log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(out_dir.join("log.jsonl"))
        .map_err(|e| e.to_string())?;
    let (started, before) = (Instant::now(), state.elapsed_s);
    let (mut last_ckpt, mut t_log, mut sum, mut n) = (Instant::now(), Instant::now(), 0f64, 0usize);
    let mut last = f64::NAN;
    while state.step < cfg.max_steps {
        let lr = cfg.lr_at(state.step);
        let l = loss(&model, &schedule, cache, train, &train_buckets, cfg, &mut rng, device)?;
        let v: f64 = l.clone().into_scalar::<f32>() as f64;
        if !v.is_finite() {
            return Err(format!("step {}: the loss is {v} (diverged); lower the learning rate", state.step));
        }
        let grads = GradientsParams::from_grads(l.backward(), &model);
        model = optim.step(lr, model, grads);
        state.step += 1;
        (sum, n) = (sum + v, n + 1);
        observer.step(state.step, v);
        if state.step % cfg.log_every.max(1) == 0 {
            last = sum / n as f64;
            let row = serde_json::json!({"kind": "train", "step": state.step, "lr": lr, "loss": last, "steps_per_s": n as f64 / t_log.elapsed().as_secs_f64()});
            writeln!(log, "{row}").map_err(|e| e.to_string())?;
            (sum, n, t_log) = (0.0, 0, Instant::now());
        }
        let done = state.step == cfg.max_steps;
        if (cfg.val_every > 0 && state.step % cfg.val_every == 0 || done) && !val.is_empty() {
            // A fixed-seed validation loss: the same batches every time.
            let mut vr = ChaCha8Rng::seed_from_u64(99);
            let valid = model.valid();
            let vdev = valid.input1.weight.device();
            let vals: Vec<f64> = (0..8)
                .map(|_| {
                    loss(&valid, &schedule, cache, val, &val_buckets, cfg, &mut vr, &vdev)
                        .map(|t| t.into_scalar::<f32>() as f64)
                })
                .collect::<Result<_, _>>()?;
            let vloss = vals.iter().sum::<f64>() / vals.len() as f64;
            writeln!(log, "{}", serde_json::json!({"kind": "val", "step": state.step, "loss": vloss}))
                .map_err(|e| e.to_string())?;
            state.best_val = Some(state.best_val.map_or(vloss, |b: f64| b.min(vloss)));
        }
        if done || last_ckpt.elapsed().as_secs_f64() > cfg.checkpoint_minutes * 60.0 {
            state.rng = RngState::of(&rng);
            state.elapsed_s = before + started.elapsed().as_secs_f64();
            save(out_dir, &model, &optim, &state)?;
            observer.checkpoint(state.step, &model.valid())?;
            last_ckpt = Instant::now();
        }
    }
    Ok(if n > 0 { sum / n as f64 } else { last })
}
