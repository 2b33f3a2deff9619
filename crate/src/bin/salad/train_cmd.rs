//! Training commands.

use super::choices::{Backend, Preset, VaePreset};
use crate::error::{io, CliError};
use clap::Args;
use salad::data::loader::load_split;
use salad::training::{Observer, Progress, Run, TrainError};
use salad::vae::{TrainConfig, VaeConfig};
use std::path::{Path, PathBuf};

#[derive(Args)]
pub struct VaeArgs {
    /// Dataset folder (the builder's output, or HumanML3D / KIT-ML).
    #[arg(long, default_value = "data/mocap")]
    pub dataset: PathBuf,
    /// Run folder: checkpoints, weights, log.
    #[arg(long, default_value = "runs/vae")]
    pub out: PathBuf,
    #[arg(long, value_enum, default_value_t = VaePreset::Web)]
    pub preset: VaePreset,
    #[arg(long, default_value_t = 20_000)]
    pub steps: usize,
    #[arg(long, default_value_t = 64)]
    pub batch: usize,
    /// Frames per training window (a multiple of 4; clips shorter are skipped).
    #[arg(long, default_value_t = 40)]
    pub window: usize,
    #[arg(long, value_enum, default_value_t = Backend::Flex)]
    pub backend: Backend,
    #[arg(long, default_value_t = 2e-4)]
    pub lr: f64,
    #[arg(long, default_value_t = 2000)]
    pub warmup: usize,
    #[arg(long, default_value_t = 1000)]
    pub val_every: usize,
    /// Validate on at most this many val clips.
    #[arg(long, default_value_t = 200)]
    pub val_clips: usize,
    #[arg(long, default_value_t = 5.0)]
    pub checkpoint_minutes: f64,
    #[arg(long, default_value_t = 1234)]
    pub seed: u64,
    /// Continue from the run folder's last checkpoint.
    #[arg(long)]
    pub resume: bool,
    /// Start a fresh run from these VAE weights (fine-tuning: new optimizer and schedule).
    #[arg(long, conflicts_with = "resume")]
    pub init: Option<PathBuf>,
    /// Weight of the heading term (drift of the integrated root rotation; 0: the official loss).
    #[arg(long, default_value_t = 0.0)]
    pub heading_weight: f32,
    /// Learning-rate decays (x0.05 each) at these fractions of --steps; a continuation that
    /// decays once late spends fewer steps at a rate too small to move.
    #[arg(long, value_delimiter = ',', default_values_t = [0.6, 0.85])]
    pub milestones: Vec<f64>,
    /// Draw a source of n clips in proportion to n^(1-S), then a label of n
    /// clips within it to n^(1-L), then a clip, then a window in it (0 and 0:
    /// uniform over all windows; data::balance).
    #[arg(long, default_value_t = 0.0)]
    pub balance_source: f64,
    /// The label power L of --balance-source's draws.
    #[arg(long, default_value_t = 0.0)]
    pub balance_label: f64,
    /// Step with burn's autodiff instead of the hand-written backward (which
    /// runs on the flex backend; docs/benchmarks.md).
    #[arg(long)]
    pub autodiff: bool,
}

pub fn vae(a: VaeArgs) -> Result<(), CliError> {
    let vae = match a.preset {
        VaePreset::Web => VaeConfig::web(),
        VaePreset::Paper => VaeConfig::paper(),
    };
    if let Some(m) = a.milestones.iter().find(|m| !(0.0..=1.0).contains(*m)) {
        return Err(format!("milestone {m} is not a fraction of the steps in [0, 1]").into());
    }
    let train = load_split(&a.dataset, "train", 1)?;
    let val = load_split(&a.dataset, "val", 1)?;
    let mut cfg = TrainConfig {
        vae,
        milestones: a.milestones.clone(),
        seed: a.seed,
        batch_size: a.batch,
        window: a.window,
        max_steps: a.steps,
        lr: a.lr,
        warmup_steps: a.warmup,
        checkpoint_minutes: a.checkpoint_minutes,
        val_every: a.val_every,
        val_max_clips: Some(a.val_clips),
        init: carried_init(&a.out, a.init.clone(), a.resume),
        loss: salad::vae::LossWeights { heading: a.heading_weight, ..Default::default() },
        balance: salad::data::balance::Balance { source: a.balance_source, label: a.balance_label },
        hand_backward: !a.autodiff,
        ..TrainConfig::default()
    };
    let names: Vec<&str> = train.clips.iter().map(|c| c.name.as_str()).collect();
    cfg.clip_weights = balanced_weights(&a.dataset, &names, &cfg.balance)?;
    let feats = |d: &salad::data::loader::Dataset| d.clips.iter().map(|c| c.features.clone()).collect::<Vec<_>>();
    println!("training the VAE on {} clips (val {}), {} steps", train.clips.len(), val.clips.len(), a.steps);
    let device = a.backend.device().autodiff();
    let (train_feats, val_feats) = (feats(&train), feats(&val));
    let data = salad::vae::VaeData { train: &train_feats, val: &val_feats, normalizer: &train.normalizer };
    let run = Run::new(&a.out).resume(a.resume).observer(Progress::new(a.steps));
    let report = salad::vae::train_on(&device, &cfg, data, run)?;
    println!("{report:#?}");
    Ok(())
}

#[derive(Args)]
pub struct DenoiserArgs {
    #[arg(long, default_value = "data/mocap")]
    pub dataset: PathBuf,
    /// Trained VAE weights (a run's vae.safetensors or vae_best.safetensors).
    #[arg(long, default_value = "runs/vae-web/vae_best.safetensors")]
    pub vae: PathBuf,
    /// Folder with the float32 text encoder (scripts/text-encoder/setup.sh).
    #[arg(long, default_value = "build/text-encoder")]
    pub text_encoder: PathBuf,
    #[arg(long, default_value = "runs/denoiser-web")]
    pub out: PathBuf,
    #[arg(long, value_enum, default_value_t = Preset::Web)]
    pub preset: Preset,
    #[arg(long, default_value_t = 50_000)]
    pub steps: usize,
    #[arg(long, default_value_t = 32)]
    pub batch: usize,
    #[arg(long, default_value_t = 5e-4)]
    pub lr: f64,
    #[arg(long, default_value_t = 2000)]
    pub warmup: usize,
    #[arg(long, default_value_t = 1000)]
    pub val_every: usize,
    #[arg(long, default_value_t = 5.0)]
    pub checkpoint_minutes: f64,
    #[arg(long, default_value_t = 1234)]
    pub seed: u64,
    #[arg(long)]
    pub resume: bool,
    /// Start a fresh run from these denoiser weights (fine-tuning: new optimizer and schedule).
    #[arg(long, conflicts_with = "resume")]
    pub init: Option<PathBuf>,
    /// Also write a model bundle (what the page and `generate` load) here at the end.
    #[arg(long)]
    pub bundle: Option<PathBuf>,
    #[arg(long, value_enum, default_value_t = Backend::Flex)]
    pub backend: Backend,
    /// Render sample motions (BVH and a PNG strip) at a checkpoint at most
    /// every this many steps (0: never).
    #[arg(long, default_value_t = 2000)]
    pub sample_every: usize,
    /// Leave out of training and validation the clips whose VAE posterior
    /// reaches past this (max |mu| + 3 sigma; the prior's is about 3).
    #[arg(long, default_value_t = 50.0)]
    pub max_latent: f32,
    /// Step with burn's autodiff instead of the hand-written backward (which
    /// runs on the flex backend, about three times as fast; docs/benchmarks.md).
    #[arg(long)]
    pub autodiff: bool,
    /// Draw a source of n clips in proportion to n^(1-S) (0: uniform over
    /// clips, 1: every source the same share; data::balance).
    #[arg(long, default_value_t = 0.0)]
    pub balance_source: f64,
    /// Then a label of n clips within it in proportion to n^(1-L) (1: every
    /// label of the source the same share), then one of its clips.
    #[arg(long, default_value_t = 0.0)]
    pub balance_label: f64,
}

/// Prompts rendered at checkpoints: two phrased like the captions, one not.
const SAMPLE_PROMPTS: [&str; 3] =
    ["a person walks forward", "a person waves with the right hand", "someone jumps on the spot twice"];

/// The progress bar, and sample motions from checkpoints.
struct Samples<'a> {
    bar: Progress,
    dir: PathBuf,
    vae: &'a salad::vae::Vae,
    text: &'a salad::text::TextEncoder,
    normalizer: &'a salad::motion::normalize::Normalizer,
    every: usize,
    last: Option<usize>,
}

impl Observer<salad::denoiser::Denoiser> for Samples<'_> {
    fn step(&mut self, step: usize, loss: f64, detail: &str) {
        Observer::<()>::step(&mut self.bar, step, loss, detail);
    }

    fn validated(&mut self, step: usize, summary: &str) {
        Observer::<()>::validated(&mut self.bar, step, summary);
    }

    fn finished(&mut self) {
        Observer::<()>::finished(&mut self.bar);
    }

    fn checkpoint(&mut self, step: usize, model: &salad::denoiser::Denoiser) -> Result<(), TrainError> {
        self.samples(step, model).map_err(|e| TrainError::Observer(Box::new(e)))
    }
}

impl Samples<'_> {
    /// Sample motions of the model at `step`, as BVH files and one strip.
    fn samples(&mut self, step: usize, model: &salad::denoiser::Denoiser) -> Result<(), CliError> {
        if self.every == 0 || self.last.is_some_and(|l| step < l + self.every) {
            return Ok(());
        }
        self.last = Some(step);
        let s = salad::pipeline::Salad {
            vae: self.vae.clone(),
            denoiser: model.clone(),
            text: self.text.clone(),
            normalizer: self.normalizer.clone(),
            schedule: salad::diffusion::NoiseSchedule::salad(),
            limits: salad::pipeline::Limits::default(),
            foot_lock: true,
        };
        let dir = self.dir.join(format!("step{step:06}"));
        std::fs::create_dir_all(&dir).map_err(io(&dir))?;
        let mut motions = Vec::new();
        for (i, p) in SAMPLE_PROMPTS.iter().enumerate() {
            let r = salad::pipeline::GenerateRequest {
                prompt: p.to_string(),
                frames: 120,
                steps: 50,
                guidance: salad::pipeline::DEFAULT_GUIDANCE,
                seed: i as u64,
            };
            let m = s.generate(&r, &mut |_: usize, _: usize| true)?;
            super::gen_cmd::write_motion(&dir.join(format!("{i}.bvh")), &m)?;
            motions.push((p.to_string(), m.poses()));
        }
        let rows: Vec<salad::render::strip::StripRow> =
            motions.iter().map(|(t, f)| salad::render::strip::StripRow { title: t.clone(), frames: f }).collect();
        salad::render::strip::save_strip(&dir.join("samples.png"), &rows, &salad::HUMANML3D, &Default::default())?;
        self.bar.println(format!("step {step}: samples in {}", dir.display()));
        Ok(())
    }
}

pub fn denoiser(a: DenoiserArgs) -> Result<(), CliError> {
    use salad::denoiser::train::{train, DenoiserTrainConfig};
    use salad::denoiser::{data::encode_clips, DenoiserConfig};
    use salad::text::cache::{CacheDType, FeatureCache};
    use salad::text::weights::{MANIFEST_FILE, TOKENIZER_FILE, WEIGHTS_F16_FILE};
    let dcfg = DenoiserConfig::preset(a.preset.as_str())?;
    let device = a.backend.device();
    let train_set = load_split(&a.dataset, "train", 1)?;
    let val_set = load_split(&a.dataset, "val", 1)?;
    let vae = salad::vae::Vae::load_weights(&a.vae, &device)?;
    // The page's half-precision text encoder, so training sees the features inference sees.
    let text_files = super::gen_cmd::text_files(&a.text_encoder, &a.text_encoder.join("served"))?;
    let encoder = salad::text::TextEncoder::from_served_bytes(
        &text_files[MANIFEST_FILE],
        &text_files[WEIGHTS_F16_FILE],
        &text_files[TOKENIZER_FILE],
        &device,
    )?;
    std::fs::create_dir_all(&a.out).map_err(io(&a.out))?;
    let cache_path = a.out.join("text_cache.safetensors");
    let cache = match FeatureCache::load(&cache_path) {
        Ok(c) if c.check_encoder(&encoder).is_ok() => c,
        _ => {
            let mut caps: Vec<&str> = vec![""];
            for c in train_set.clips.iter().chain(&val_set.clips) {
                caps.extend(c.captions.iter().map(|l| l.caption.as_str()));
            }
            println!("encoding {} captions once", caps.len());
            let c = FeatureCache::build(&encoder, &caps, CacheDType::F16, 64)?;
            c.save(&cache_path)?;
            c
        }
    };
    let norm = &train_set.normalizer;
    let (mut train_lat, train_names, dropped) =
        far_posteriors_out(encode_clips(&vae, &train_set.clips, norm, &device)?, &train_set.clips, a.max_latent);
    let balance = salad::data::balance::Balance { source: a.balance_source, label: a.balance_label };
    let names: Vec<&str> = train_names.iter().map(String::as_str).collect();
    if let Some(weights) = balanced_weights(&a.dataset, &names, &balance)? {
        for (clip, w) in train_lat.iter_mut().zip(&weights) {
            clip.weight = *w;
        }
    }
    let (val_lat, _, val_dropped) =
        far_posteriors_out(encode_clips(&vae, &val_set.clips, norm, &device)?, &val_set.clips, a.max_latent);
    let stats = salad::denoiser::data::LatentStats::of(&train_lat, 3);
    println!(
        "training latents: rms of posterior means {:.3}, mean posterior sigma {:.3}",
        stats.mu_rms, stats.sigma_mean
    );
    for (name, reach) in dropped.iter().chain(&val_dropped) {
        println!(
            "  left out {name}: its posterior reaches {reach:.1} (max |mu| + 3 sigma; --max-latent {})",
            a.max_latent
        );
    }
    for (i, reach) in &stats.worst {
        println!("  farthest kept: {} ({reach:.1})", train_names[*i]);
    }
    let cfg = DenoiserTrainConfig {
        denoiser: DenoiserConfig { latent_dim: vae.config.latent_dim, text_dim: encoder.hidden_size(), ..dcfg },
        seed: a.seed,
        batch_size: a.batch,
        max_steps: a.steps,
        lr: a.lr,
        warmup_steps: a.warmup,
        checkpoint_minutes: a.checkpoint_minutes,
        val_every: a.val_every,
        init: carried_init(&a.out, a.init.clone(), a.resume),
        hand_backward: !a.autodiff,
        balance,
        ..DenoiserTrainConfig::default()
    };
    let cfg_path = a.out.join("train_config.json");
    std::fs::write(&cfg_path, serde_json::to_vec_pretty(&cfg).unwrap()).map_err(io(&cfg_path))?;
    println!("training the denoiser on {} clips (val {}), {} steps", train_lat.len(), val_lat.len(), a.steps);
    let observer = Samples {
        bar: Progress::new(a.steps),
        dir: a.out.join("samples"),
        vae: &vae,
        text: &encoder,
        normalizer: norm,
        every: a.sample_every,
        last: None,
    };
    let run = Run::new(&a.out).resume(a.resume).observer(observer);
    let last = train(&device.autodiff(), &cfg, &train_lat, &val_lat, &cache, run)?;
    println!("final training loss {last:.4}");
    if let Some(dir) = &a.bundle {
        super::gen_cmd::bundle(super::gen_cmd::BundleArgs {
            vae: a.vae.clone(),
            denoiser: a.out.join("denoiser.safetensors"),
            dataset: a.dataset.clone(),
            text_encoder: a.text_encoder.clone(),
            out: dir.clone(),
            full_precision: false,
            description: format!("{} preset, denoiser {} steps on {}", a.preset.as_str(), a.steps, a.dataset.display()),
        })?;
    }
    Ok(())
}

/// The clips' draw weights under `balance` (None when it is uniform), and the
/// share of the draws each source gets, printed.
fn balanced_weights(
    dataset: &Path,
    names: &[&str],
    balance: &salad::data::balance::Balance,
) -> Result<Option<Vec<f64>>, CliError> {
    if balance.is_uniform() {
        return Ok(None);
    }
    let labels = salad::data::loader::load_labels(dataset)?;
    let weights = balance.weights(names, &labels)?;
    let total: f64 = weights.iter().sum();
    let mut shares: std::collections::BTreeMap<&str, f64> = Default::default();
    for (n, w) in names.iter().zip(&weights) {
        *shares.entry(salad::data::balance::source_of(n)).or_default() += w / total;
    }
    let shares: Vec<String> = shares.iter().map(|(s, f)| format!("{s} {:.0} %", 100.0 * f)).collect();
    println!("balanced draws (source power {}, label power {}): {}", balance.source, balance.label, shares.join(", "));
    Ok(Some(weights))
}

/// Leave out the clips whose posterior reaches past `limit`
/// ([`salad::denoiser::data::far_from_prior`]): the kept clips with their
/// names, and the names and reach of those left out.
fn far_posteriors_out(
    lat: Vec<salad::denoiser::data::LatentClip>,
    clips: &[salad::data::loader::Clip],
    limit: f32,
) -> (Vec<salad::denoiser::data::LatentClip>, Vec<String>, Vec<(String, f32)>) {
    let far = salad::denoiser::data::far_from_prior(&lat, limit);
    let (mut kept, mut names, mut dropped) = (Vec::new(), Vec::new(), Vec::new());
    for (i, (l, c)) in lat.into_iter().zip(clips).enumerate() {
        if far.binary_search(&i).is_ok() {
            dropped.push((c.name.clone(), l.reach()));
        } else {
            kept.push(l);
            names.push(c.name.clone());
        }
    }
    (kept, names, dropped)
}

/// The weights a run started from, for its `train_config.json`: `--init`, or on
/// `--resume` (which takes no `--init`) the one the run's earlier config names,
/// so resuming keeps the record of where the run began.
fn carried_init(out: &Path, init: Option<PathBuf>, resume: bool) -> Option<PathBuf> {
    if init.is_some() || !resume {
        return init;
    }
    let text = std::fs::read_to_string(out.join("train_config.json")).ok()?;
    let cfg: serde_json::Value = serde_json::from_str(&text).ok()?;
    cfg.get("init")?.as_str().map(PathBuf::from)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resume_carries_the_init_of_the_earlier_config() {
        let dir = std::env::temp_dir().join(format!("salad-carried-init-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let given = Some(PathBuf::from("a.bin"));
        assert_eq!(carried_init(&dir, given.clone(), false), given);
        assert_eq!(carried_init(&dir, None, true), None, "no earlier config");
        std::fs::write(dir.join("train_config.json"), r#"{"init": "checkpoints/vae.safetensors", "seed": 1}"#).unwrap();
        assert_eq!(carried_init(&dir, None, true), Some(PathBuf::from("checkpoints/vae.safetensors")));
        assert_eq!(carried_init(&dir, None, false), None, "a fresh run starts from nothing");
        std::fs::write(dir.join("train_config.json"), r#"{"init": null}"#).unwrap();
        assert_eq!(carried_init(&dir, None, true), None);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
