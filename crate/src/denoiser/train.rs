//! Training the denoiser: v-prediction MSE over the valid latent frames,
//! captions dropped to the empty prompt with p = 0.1 (for guidance), AdamW
//! with warm-up and a step decay, in the shared loop of [`crate::training`].

use super::data::{frame_mask, sample_batch, text_batch, LatentClip, LengthBuckets};
use super::{Conditioning, Denoiser, DenoiserConfig, NoControl};
use crate::diffusion::NoiseSchedule;
use crate::text::cache::FeatureCache;
pub use crate::training::TrainError;
use crate::training::{io, LoopConfig, LrSchedule, Run, Task, Validation};
use burn::module::Module;
use burn::optim::{AdamWConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};
use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use std::path::Path;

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
    pub fn schedule(&self) -> LrSchedule {
        LrSchedule {
            lr: self.lr,
            warmup_steps: self.warmup_steps,
            milestones: vec![self.milestone],
            gamma: self.gamma,
            max_steps: self.max_steps,
        }
    }

    pub fn lr_at(&self, step: usize) -> f64 {
        self.schedule().at(step)
    }

    fn optimizer(&self) -> ModuleOptimizer {
        AdamWConfig::new().with_weight_decay(self.weight_decay).init()
    }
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

fn values_of<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>, TrainError> {
    t.into_data().try_into_vec::<f32>().map_err(|e| TrainError::Data(format!("{e:?}")))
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

/// The denoiser's part of a run.
struct DenoiserTask<'a> {
    cfg: &'a DenoiserTrainConfig,
    schedule: NoiseSchedule,
    cache: &'a FeatureCache,
    train: &'a [LatentClip],
    val: &'a [LatentClip],
    buckets: (LengthBuckets, LengthBuckets),
    hand: bool,
}

impl Task for DenoiserTask<'_> {
    type Model = Denoiser;
    type Loss = f64;

    fn name(&self) -> &'static str {
        "denoiser"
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
        serde_json::to_value(&self.cfg.denoiser).expect("a denoiser config serialises")
    }

    fn train_config(&self) -> serde_json::Value {
        serde_json::to_value(self.cfg).expect("a train config serialises")
    }

    fn new_model(&self, device: &Device) -> Result<Denoiser, TrainError> {
        Ok(self.cfg.denoiser.init(device)?)
    }

    fn initial_model(&self, device: &Device) -> Result<Denoiser, TrainError> {
        let Some(path) = &self.cfg.init else { return Ok(materialized(self.new_model(device)?)) };
        let bytes = std::fs::read(path).map_err(io(path))?;
        let (m, c) =
            Denoiser::load_bytes(&bytes, device).map_err(|e| TrainError::Config(format!("{}: {e}", path.display())))?;
        if c != self.cfg.denoiser {
            return Err(TrainError::Config(format!(
                "{}: its denoiser config {c:?} differs from the requested {:?}",
                path.display(),
                self.cfg.denoiser
            )));
        }
        Ok(m)
    }

    fn step(
        &mut self,
        model: &Denoiser,
        step: usize,
        rng: &mut ChaCha8Rng,
        device: &Device,
    ) -> Result<(f64, GradientsParams), TrainError> {
        let d = draw(&self.schedule, self.cache, self.train, &self.buckets.0, self.cfg, rng, device)?;
        if self.hand {
            // Dropout masks from the step, not the batch stream: both paths draw the same batches.
            let seed = self.cfg.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ step as u64;
            return hand_written_step(model, d, seed);
        }
        let l = loss(model, d, self.cfg.denoiser.latent_dim, device);
        Ok((l.clone().into_scalar::<f32>() as f64, GradientsParams::from_grads(l.backward(), model)))
    }

    /// A fixed-seed validation loss: the same 8 batches every time.
    fn validate(&mut self, model: &Denoiser) -> Result<Option<Validation>, TrainError> {
        if self.val.is_empty() {
            return Ok(None);
        }
        let mut vr = ChaCha8Rng::seed_from_u64(99);
        let device = model.input1.weight.device();
        let mut sum = 0.0;
        for _ in 0..8 {
            let d = draw(&self.schedule, self.cache, self.val, &self.buckets.1, self.cfg, &mut vr, &device)?;
            sum += loss(model, d, self.cfg.denoiser.latent_dim, &device).into_scalar::<f32>() as f64;
        }
        let v = sum / 8.0;
        Ok(Some(Validation {
            fields: serde_json::json!({ "loss": v }),
            score: v,
            summary: format!("validation loss {v:.4}"),
        }))
    }

    fn checkpointed(&mut self, model: &Denoiser, dir: &Path) -> Result<(), TrainError> {
        let weights = dir.join("denoiser.safetensors");
        std::fs::write(&weights, model.to_bytes(&self.cfg.denoiser)?).map_err(io(&weights))
    }
}

/// Train on latent clips (from [`super::data::encode_clips`]) with cached
/// caption features, in the shared loop ([`crate::training::run`]). `device`
/// must have autodiff. Writes into `run.dir` the checkpoint, `denoiser.safetensors`
/// (weights for shipping, at each checkpoint) and `log.jsonl`; returns the
/// mean training loss of the last logging interval.
pub fn train(
    device: &Device,
    cfg: &DenoiserTrainConfig,
    train: &[LatentClip],
    val: &[LatentClip],
    cache: &FeatureCache,
    run: Run<'_, Denoiser>,
) -> Result<f64, TrainError> {
    if train.is_empty() {
        return Err(TrainError::Config("no training clips".into()));
    }
    let buckets = (LengthBuckets::new(train, cfg.length_buckets), LengthBuckets::new(val, cfg.length_buckets));
    let hand = hand_written(cfg, device);
    let mut task = DenoiserTask { cfg, schedule: NoiseSchedule::salad(), cache, train, val, buckets, hand };
    Ok(crate::training::run(&mut task, device, run)?.1.last_train)
}
