//! Tests of training: overfitting, checkpoint round trips, the whole loop.

use std::time::Instant;

use burn::module::Module;
use burn::tensor::{Device, Tensor, TensorData};
use rand::rngs::ChaCha8Rng;
use rand::SeedableRng;

use super::train::{train_on, train_step, TrainConfig, VaeData, WindowSampler};
use super::{LossWeights, Vae, VaeConfig};
use crate::motion::normalize::Normalizer;
use crate::motion::{Features, Layout};
use crate::training::checkpoint::{self, RngState, RunState};
use crate::training::Run;

/// A synthetic but plausible 263-dim clip at 20 fps: a standing pose whose
/// joints sway with slow sines, a steady forward walk, smooth 6D rotations,
/// local velocities as the frame differences and alternating foot contacts.
pub fn sine_clip(frames: usize, phase: f32) -> Features {
    let l = Layout::new(22);
    let mut data = vec![0.0f32; frames * 263];
    for t in 0..frames {
        let s = t as f32 / 20.0 * std::f32::consts::TAU + phase;
        let row = &mut data[t * 263..(t + 1) * 263];
        row[..4].copy_from_slice(&[0.01 * s.sin(), 0.0, 0.05 + 0.01 * (2.0 * s).cos(), 0.93 + 0.02 * (2.0 * s).sin()]);
        for j in 0..21 {
            let k = j as f32;
            let (x, y, z) = (0.15 * (k * 1.3).sin(), 0.1 + 0.075 * k, 0.05 * (k * 0.7).cos());
            let w = 0.05 * (s + 0.3 * k).sin();
            let r = l.ric().start + 3 * j;
            row[r..r + 3].copy_from_slice(&[x + w, y + 0.3 * w, z - w]);
            let o = l.rot().start + 6 * j;
            let a = 0.3 * (s + k).sin();
            row[o..o + 6].copy_from_slice(&[a.cos(), 0.0, a.sin(), 0.0, 1.0, 0.0]);
        }
        for j in 0..22 {
            let v = l.vel().start + 3 * j;
            let k = j as f32;
            let dw = 0.05 * (s + 0.3 * k).cos() * std::f32::consts::TAU / 20.0;
            row[v..v + 3].copy_from_slice(&[dw, 0.3 * dw, 0.05 - dw]);
        }
        let c = l.contact().start;
        let left = ((s / std::f32::consts::PI).floor() as i64).rem_euclid(2) as f32;
        row[c..c + 4].copy_from_slice(&[left, left, 1.0 - left, 1.0 - left]);
    }
    Features { dim: 263, data }
}

fn quiet(mut cfg: TrainConfig) -> TrainConfig {
    cfg.vae.dropout = 0.0;
    cfg.milestones = vec![];
    cfg.warmup_steps = 5;
    cfg.lr = 2e-3;
    cfg
}

fn batch_of(clip: &Features, norm: &Normalizer, b: usize, w: usize, dev: &Device) -> Tensor<3> {
    let mut data = Vec::new();
    for i in 0..b {
        let start = i * 8;
        data.extend(
            norm.normalize(&Features { dim: 263, data: clip.data[start * 263..(start + w) * 263].to_vec() }).data,
        );
    }
    Tensor::from_data(TensorData::new(data, [b, w, 263]), dev)
}

#[test]
fn loss_goes_down_when_overfitting_one_clip() {
    let dev = Device::flex().autodiff();
    let clip = sine_clip(64, 0.0);
    let norm = Normalizer::fit(&[&clip], 22).unwrap();
    let cfg = quiet(TrainConfig::default());
    let mut model = Vae::new(&cfg.vae, &dev).unwrap();
    let mut optim = cfg.optimizer();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let x = batch_of(&clip, &norm, 2, 32, &dev);
    let (t0, steps) = (Instant::now(), 150);
    let mut losses = Vec::new();
    for step in 0..steps {
        let (m, v) = train_step(model, &mut optim, x.clone(), &mut rng, &cfg.loss, (cfg.lr_at(step), step)).unwrap();
        model = m;
        losses.push(v.recon);
    }
    let rate = steps as f64 / t0.elapsed().as_secs_f64();
    let first: f32 = losses[..10].iter().sum::<f32>() / 10.0;
    let last: f32 = losses[steps - 10..].iter().sum::<f32>() / 10.0;
    println!("overfit: recon loss {first:.4} -> {last:.4} in {steps} steps ({rate:.1} steps/s)");
    assert!(last < 0.25 * first, "{first} -> {last}");
}

#[test]
fn checkpoint_resume_continues_exactly() {
    let dev = Device::flex().autodiff();
    let clips = vec![sine_clip(80, 0.0), sine_clip(72, 1.0)];
    let norm = Normalizer::fit(&clips.iter().collect::<Vec<_>>(), 22).unwrap();
    let cfg = quiet(TrainConfig { batch_size: 2, window: 16, ..TrainConfig::default() });
    let (sampler, _) = WindowSampler::new(&clips, cfg.window);
    let start = Vae::new(&cfg.vae, &dev).unwrap();
    let run =
        |model: Vae, optim: &mut burn::optim::ModuleOptimizer, rng: &mut ChaCha8Rng, steps: std::ops::Range<usize>| {
            let mut model = model;
            for step in steps {
                let x = sampler.batch(rng, cfg.batch_size, &norm);
                let x = Tensor::from_data(TensorData::new(x, [cfg.batch_size, cfg.window, 263]), &dev);
                model = train_step(model, optim, x, rng, &cfg.loss, (cfg.lr_at(step), step)).unwrap().0;
            }
            model
        };
    // Uninterrupted: 6 steps.
    let (mut opt_a, mut rng_a) = (cfg.optimizer(), ChaCha8Rng::seed_from_u64(9));
    let a = run(start.clone(), &mut opt_a, &mut rng_a, 0..6);
    // Interrupted after 3 steps, saved, loaded, 3 more.
    let (mut opt_b, mut rng_b) = (cfg.optimizer(), ChaCha8Rng::seed_from_u64(9));
    let b = run(start, &mut opt_b, &mut rng_b, 0..3);
    let dir = std::env::temp_dir().join(format!("salad-vae-ckpt-{}", std::process::id()));
    let state = RunState {
        step: 3,
        rng: RngState::of(&rng_b),
        model: serde_json::to_value(&cfg.vae).unwrap(),
        train_config: serde_json::Value::Null,
        best_val: None,
        elapsed_s: 1.0,
    };
    checkpoint::save(&dir, &b, &opt_b, &state).unwrap();
    checkpoint::save(&dir, &b, &opt_b, &state).unwrap(); // overwriting works too
    drop((b, opt_b, rng_b));
    let loaded =
        checkpoint::load(&dir, cfg.optimizer(), |_| Ok(Vae::new(&cfg.vae, &dev)?)).unwrap().expect("a checkpoint");
    assert_eq!(loaded.state.step, 3);
    let mut opt_b = loaded.optim;
    let mut rng_b = loaded.state.rng.restore().unwrap();
    let b = run(loaded.model, &mut opt_b, &mut rng_b, 3..6);
    let z = Tensor::<4>::from_data(
        TensorData::new((0..4 * 7 * 32).map(|i| (i as f32 * 0.37).sin()).collect::<Vec<f32>>(), [1, 4, 7, 32]),
        &dev.clone().inner(),
    );
    let da = a.valid().decode(z.clone()).unwrap().into_data();
    let db = b.valid().decode(z).unwrap().into_data();
    assert_eq!(da, db, "resumed training differs from uninterrupted training");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn train_writes_checkpoints_logs_weights_and_resumes() {
    let dev = Device::flex().autodiff();
    let train = vec![sine_clip(80, 0.0), sine_clip(100, 2.0), sine_clip(10, 0.0)];
    let val = vec![sine_clip(70, 0.5), sine_clip(9, 0.0)];
    let norm = Normalizer::fit(&train.iter().collect::<Vec<_>>(), 22).unwrap();
    let cfg = TrainConfig {
        batch_size: 2,
        window: 16,
        max_steps: 4,
        val_every: 2,
        log_every: 2,
        checkpoint_minutes: 0.0,
        ..quiet(TrainConfig::default())
    };
    let dir = std::env::temp_dir().join(format!("salad-vae-train-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    let data = VaeData { train: &train, val: &val, normalizer: &norm };
    let report = train_on(&dev, &cfg, data, Run::new(&dir)).unwrap();
    assert_eq!((report.steps, report.resumed_from), (4, None));
    assert_eq!((report.skipped_train_clips, report.skipped_val_clips), (1, 1));
    let val_stats = report.last_val.unwrap();
    assert_eq!(val_stats.frames, 68);
    assert!(val_stats.mpjpe_mm.is_finite() && val_stats.mpjpe_mm > 0.0);
    for f in [
        "checkpoint/model.bpk",
        "checkpoint/optim.bpk",
        "checkpoint/state.json",
        "vae.safetensors",
        "vae_best.safetensors",
        "train_config.json",
    ] {
        assert!(dir.join(f).exists(), "{f}");
    }
    // The shipped weights load on a plain device.
    Vae::load_weights(&report.weights, &Device::flex()).unwrap();
    // Resume to 6 steps.
    let cfg6 = TrainConfig { max_steps: 6, ..cfg.clone() };
    let report = train_on(&dev, &cfg6, data, Run::new(&dir).resume(true)).unwrap();
    assert_eq!((report.steps, report.resumed_from), (6, Some(4)));
    let log = std::fs::read_to_string(dir.join("log.jsonl")).unwrap();
    let rows: Vec<serde_json::Value> = log.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(rows.iter().filter(|r| r["kind"] == "train").count(), 3);
    assert_eq!(rows.iter().filter(|r| r["kind"] == "val").count(), 3);
    assert!(rows.iter().all(|r| r["step"].as_u64().is_some()));
    // A mismatched architecture refuses to resume.
    let mut other = cfg6.clone();
    other.vae = VaeConfig { latent_dim: 16, ..cfg6.vae.clone() };
    assert!(train_on(&dev, &other, data, Run::new(&dir).resume(true)).unwrap_err().to_string().contains("differs"));
    // Fine-tuning starts from the given weights: at lr 0 they come out unchanged
    // (a random start would not).
    let ft = dir.join("ft");
    let init = dir.join("vae.safetensors");
    let cfg_ft = TrainConfig { init: Some(init.clone()), lr: 0.0, max_steps: 2, val_every: 0, ..cfg.clone() };
    let report = train_on(&dev, &cfg_ft, data, Run::new(&ft)).unwrap();
    assert_eq!((report.steps, report.resumed_from), (2, None));
    assert_eq!(std::fs::read(ft.join("vae.safetensors")).unwrap(), std::fs::read(&init).unwrap());
    let bad = TrainConfig { vae: VaeConfig { latent_dim: 16, ..cfg.vae.clone() }, ..cfg_ft.clone() };
    assert!(train_on(&dev, &bad, data, Run::new(dir.join("ft2"))).unwrap_err().to_string().contains("differs"));
    let missing = TrainConfig { init: Some(dir.join("nope.bin")), ..cfg_ft };
    assert!(train_on(&dev, &missing, data, Run::new(dir.join("ft3"))).unwrap_err().to_string().contains("nope.bin"));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn lr_schedule_warms_up_and_decays() {
    let cfg = TrainConfig { max_steps: 1000, warmup_steps: 100, ..TrainConfig::default() };
    assert!((cfg.lr_at(0) - 2e-6).abs() < 1e-12);
    assert!((cfg.lr_at(99) - 2e-4).abs() < 1e-12);
    assert!((cfg.lr_at(599) - 2e-4).abs() < 1e-12);
    assert!((cfg.lr_at(600) - 1e-5).abs() < 1e-12);
    assert!((cfg.lr_at(900) - 5e-7).abs() < 1e-12);
    let _ = LossWeights::default();
}

/// Speed of one training step at the default batch (run with --ignored --nocapture).
#[test]
#[ignore]
fn bench_train_step() {
    let dev = Device::flex().autodiff();
    let clip = sine_clip(64 + 8 * 64, 0.0);
    let norm = Normalizer::fit(&[&clip], 22).unwrap();
    let cfg = TrainConfig::default();
    let mut model = Vae::new(&cfg.vae, &dev).unwrap();
    let mut optim = cfg.optimizer();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let x = batch_of(&clip, &norm, cfg.batch_size, cfg.window, &dev);
    for i in 0..6 {
        let t = Instant::now();
        model = train_step(model, &mut optim, x.clone(), &mut rng, &cfg.loss, (1e-4, 0)).unwrap().0;
        println!("step {i}: {:.3} s", t.elapsed().as_secs_f64());
    }
}

#[test]
fn weighted_windows_follow_the_clip_weights() {
    // Clip 0 is long (many windows) but weighs 1; clip 1 is short and weighs 3.
    let clips = vec![sine_clip(200, 0.0), sine_clip(24, 1.0), sine_clip(8, 2.0)];
    let norm = Normalizer::fit(&clips.iter().collect::<Vec<_>>(), 22).unwrap();
    let (s, skipped) = WindowSampler::weighted(&clips, 16, &[1.0, 3.0, 5.0]).unwrap();
    assert_eq!(skipped, 1, "the 8-frame clip is shorter than a window");
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let n = 4000;
    let x = s.batch(&mut rng, n, &norm);
    // A window from clip 1 starts with one of its first 9 rows.
    let from_short = (0..n)
        .filter(|&b| (0..9).any(|t| normalised_row(&clips[1], t, &norm) == x[b * 16 * 263..b * 16 * 263 + 263]))
        .count();
    let share = from_short as f64 / n as f64;
    assert!((share - 0.75).abs() < 0.03, "clip 1's share {share}, expected 3/4");
    assert!(WindowSampler::weighted(&clips, 16, &[1.0]).is_err());
    assert!(WindowSampler::weighted(&clips, 16, &[0.0, 0.0, 1.0]).is_err(), "only the skipped clip weighs");
}

fn normalised_row(c: &Features, t: usize, norm: &Normalizer) -> Vec<f32> {
    c.row(t).iter().zip(&norm.mean).zip(&norm.std).map(|((v, m), s)| (v - m) / s).collect()
}
