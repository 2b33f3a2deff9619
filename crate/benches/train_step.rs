//! Seconds per training step, achieved GFLOP/s and peak memory, beside the
//! official PyTorch code on the same machine.
//!
//! `cargo bench -p salad --bench train_step [-- SHAPE… [--steps N] [--torch]]`
//!
//! Shapes: `small-49`, `small-16`, `paper-49`, `paper-16` (one denoiser step:
//! forward, v-prediction MSE, backward, AdamW; batch 32, latents
//! [32, T, 7, 32], 77 text tokens of which 12 valid, as
//! `shared/perf/torch_train_bench.py`), `vae` (one VAE step at its
//! training batch, 64 windows of 64 frames) and `evaluator` (one step of the
//! text-motion evaluator at its batch, synthetic clips). Default: all six. Each shape
//! runs in its own process so its peak resident memory (VmHWM) is its own.
//! `--torch` runs the PyTorch reference in the same run for the ratio column:
//! it needs `SALAD_TORCH_PYTHON` (a Python with torch, numpy and einops) and
//! `SALAD_SRC` (a checkout of the official code); see docs/benchmarks.md.

use burn::optim::{AdamWConfig, GradientsParams};
use burn::tensor::{Device, Distribution, Tensor};
use rand::SeedableRng;
use salad::backprop::vae::VaeBatch;
use salad::backprop::{loss_and_grads, Batch};
use salad::denoiser::{Conditioning, DenoiserConfig, NoControl};
use salad::vae::{vae_loss, LossWeights, Vae, VaeConfig};
use std::process::Command;
use std::time::Instant;

#[global_allocator]
static ALLOC: mimalloc::MiMalloc = mimalloc::MiMalloc;

const SHAPES: [&str; 6] = ["small-49", "small-16", "paper-49", "paper-16", "vae", "evaluator"];
const BATCH: usize = 32;
const TEXT_LEN: usize = 77;
const TEXT_VALID: usize = 12;

fn peak_rss_mb() -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_into_vec::<f32>().expect("f32")
}

/// Median seconds of `steps` calls after two warm-ups.
fn median_s(steps: usize, mut f: impl FnMut()) -> f64 {
    f();
    f();
    let mut s: Vec<f64> = (0..steps)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .collect();
    s.sort_by(f64::total_cmp);
    s[steps / 2]
}

fn denoiser_step(cfg: &DenoiserConfig, frames: usize, steps: usize) -> (f64, f64) {
    let dev = Device::flex().autodiff();
    let normal = Distribution::Normal(0.0, 1.0);
    let mut net = cfg.init(&dev).expect("preset");
    let mut optim = AdamWConfig::new().with_weight_decay(1e-6).init();
    let x = Tensor::<4>::random([BATCH, frames, 7, cfg.latent_dim], normal, &dev);
    let target = Tensor::<4>::random([BATCH, frames, 7, cfg.latent_dim], normal, &dev);
    let cond = Conditioning {
        text: Tensor::random([BATCH, TEXT_LEN, cfg.text_dim], normal, &dev),
        text_lengths: vec![TEXT_VALID; BATCH],
        motion_lengths: vec![frames; BATCH],
    };
    let t: Vec<usize> = (0..BATCH).map(|i| (i * 997) % 1000).collect();
    let engine = std::env::var("SALAD_BENCH_BURN").is_err();
    let (xs, ts, texts) = (values(x.clone()), values(target.clone()), values(cond.text.clone()));
    let mut seed = 0u64;
    let secs = median_s(steps, || {
        let grads = if engine {
            let batch = Batch {
                x: &xs,
                target: &ts,
                steps: &t,
                text: &texts,
                text_lengths: &cond.text_lengths,
                motion_lengths: &cond.motion_lengths,
                frames,
            };
            seed += 1;
            loss_and_grads(&net, &batch, seed, &Device::flex()).expect("batch").1
        } else {
            let pred = net.forward(x.clone(), &t, &cond, &mut NoControl);
            let loss = (pred - target.clone()).powi_scalar(2).mean();
            GradientsParams::from_grads(loss.backward(), &net)
        };
        net = optim.step(1e-4, net.clone(), grads);
    });
    // Forward + backward ≈ 3 × the forward's matmul FLOPs.
    let flops = 3.0 * BATCH as f64 * cfg.matmul_flops(frames, TEXT_LEN);
    (secs, flops)
}

fn vae_step(steps: usize) -> (f64, f64) {
    use rand::RngExt;
    let dev = Device::flex().autodiff();
    let cfg = VaeConfig::paper();
    let mut vae = Vae::new(&cfg, &dev).expect("preset");
    let mut optim = AdamWConfig::new().init();
    let x = Tensor::<3>::random([64, 64, vae.feature_dim()], Distribution::Normal(0.0, 1.0), &dev);
    let xs = values(x.clone());
    let mut rng = rand::rngs::ChaCha8Rng::seed_from_u64(0);
    let weights = LossWeights::default();
    let engine = std::env::var("SALAD_BENCH_BURN").is_err();
    let secs = median_s(steps, || {
        let grads = if engine {
            let n = 64 * 16 * vae.body_parts() * cfg.latent_dim;
            let eps = salad::vae::model::posterior_noise(n, &mut rng);
            let batch = VaeBatch { x: &xs, batch: 64, frames: 64, eps: &eps, dropout_seed: rng.random() };
            salad::backprop::vae::loss_and_grads(&vae, &batch, &weights, 22, &Device::flex()).expect("batch").1
        } else {
            let out = vae.forward(x.clone(), &mut rng).expect("shape");
            let loss = vae_loss(&out, x.clone(), &weights, 22);
            GradientsParams::from_grads(loss.total.backward(), &vae)
        };
        vae = optim.step(1e-4, vae.clone(), grads);
    });
    (secs, f64::NAN)
}

/// One evaluator step at its training batch (64 caption pairs + 64 labelled clips, crops
/// of 40-160 frames) on synthetic clips and sentence embeddings.
fn evaluator_step(steps: usize) -> (f64, f64) {
    use salad::evaluation::train::{step_loss, EvalClip, EvaluatorTrainConfig};
    use salad::evaluation::EvaluatorConfig;
    let dev = Device::flex().autodiff();
    let labels: Vec<String> = (0..26).map(|i| format!("label{i}")).collect();
    let cfg = EvaluatorTrainConfig::new(EvaluatorConfig::new(labels));
    let mut rng = rand::rngs::ChaCha8Rng::seed_from_u64(0);
    let normal = rand_distr::StandardNormal;
    use rand::RngExt;
    let clips: Vec<EvalClip> = (0..256)
        .map(|i| {
            let frames = 160 + i % 37;
            let features = (0..frames * 263).map(|_| rng.sample::<f32, _>(normal)).collect();
            EvalClip { name: format!("c{i}"), features, frames, sentences: vec![i], label: Some(i % 26) }
        })
        .collect();
    let table: Vec<Vec<f32>> = (0..256)
        .map(|_| {
            let v: Vec<f32> = (0..384).map(|_| rng.sample::<f32, _>(normal)).collect();
            let n = v.iter().map(|x| x * x).sum::<f32>().sqrt();
            v.into_iter().map(|x| x / n).collect()
        })
        .collect();
    let labelled: Vec<&EvalClip> = clips.iter().collect();
    let mut model = cfg.evaluator.init(&dev).expect("config");
    let mut optim = AdamWConfig::new().init();
    let secs = median_s(steps, || {
        let loss = step_loss(&model, &clips, &labelled, &table, &cfg, &mut rng, &dev);
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        model = optim.step(1e-3, model.clone(), grads);
    });
    (secs, f64::NAN)
}

/// One shape in this process: prints `shape seconds gflops peak_mb`.
fn child(shape: &str, steps: usize) {
    let (secs, flops) = match shape {
        "small-49" => denoiser_step(&DenoiserConfig::small(), 49, steps),
        "small-16" => denoiser_step(&DenoiserConfig::small(), 16, steps),
        "paper-49" => denoiser_step(&DenoiserConfig::paper(), 49, steps.min(5)),
        "paper-16" => denoiser_step(&DenoiserConfig::paper(), 16, steps),
        "vae" => vae_step(steps),
        "evaluator" => evaluator_step(steps),
        s => panic!("unknown shape {s:?}: one of {SHAPES:?}"),
    };
    println!("RESULT {shape} {secs:.4} {:.2} {:.0}", flops / secs / 1e9, peak_rss_mb());
}

/// The PyTorch reference's seconds and peak MB for `shape`, when it can run.
fn torch(shape: &str, steps: usize) -> Option<(f64, f64)> {
    let python = std::env::var("SALAD_TORCH_PYTHON").ok()?;
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/../scripts/bench/torch_train_step.py");
    let out = Command::new(python).args([script, shape, &steps.to_string()]).output().ok()?;
    if !out.status.success() {
        eprintln!("torch reference for {shape} failed:\n{}", String::from_utf8_lossy(&out.stderr));
        return None;
    }
    let v = result_numbers(&out.stdout)?;
    Some((*v.first()?, *v.get(1)?))
}

/// The numbers of the `RESULT shape n1 n2 …` line of a program's output.
fn result_numbers(stdout: &[u8]) -> Option<Vec<f64>> {
    let text = String::from_utf8_lossy(stdout);
    let line = text.lines().find_map(|l| l.strip_prefix("RESULT "))?;
    Some(line.split_whitespace().skip(1).filter_map(|x| x.parse().ok()).collect())
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).filter(|a| a != "--bench").collect();
    let steps = args
        .iter()
        .position(|a| a == "--steps")
        .and_then(|i| args.get(i + 1))
        .and_then(|s| s.parse().ok())
        .unwrap_or(7);
    if let Some(i) = args.iter().position(|a| a == "--child") {
        return child(&args[i + 1], steps);
    }
    let with_torch = args.iter().any(|a| a == "--torch");
    let mut shapes: Vec<&str> = args.iter().map(String::as_str).filter(|a| SHAPES.contains(a)).collect();
    if shapes.is_empty() {
        shapes = SHAPES.to_vec();
    }
    let exe = std::env::current_exe().expect("own path");
    println!("| shape | salad s/step | GFLOP/s | peak MB | PyTorch s/step | PyTorch peak MB | ratio |");
    println!("|---|---|---|---|---|---|---|");
    for shape in shapes {
        let out = Command::new(&exe)
            .args(["--child", shape, "--steps", &steps.to_string()])
            .output()
            .expect("run the benchmark's own child");
        let Some(v) = result_numbers(&out.stdout).filter(|v| !v.is_empty()) else {
            eprintln!("{shape}: no result\n{}", String::from_utf8_lossy(&out.stderr));
            continue;
        };
        let (secs, gflops, mb) = (v[0], v.get(1).copied().unwrap_or(f64::NAN), v.get(2).copied().unwrap_or(f64::NAN));
        // The official code has no evaluator of this design to time.
        let reference = if with_torch && shape != "evaluator" { torch(shape, steps) } else { None };
        let (ts, tmb, ratio) = match reference {
            Some((ts, tmb)) => (format!("{ts:.3}"), format!("{tmb:.0}"), format!("{:.2}×", secs / ts)),
            None => ("-".into(), "-".into(), "-".into()),
        };
        println!("| {shape} | {secs:.3} | {gflops:.1} | {mb:.0} | {ts} | {tmb} | {ratio} |");
    }
}
