//! Native speed of the denoiser and of a whole generation (criterion).
//!
//! `cargo bench -p salad --bench denoiser` — forward passes at the three presets
//! on both CPU backends, batch 2 (the two guidance branches) of 49 × 7 latent
//! tokens (196 frames) and of 16 × 7 (64 frames); then, when a bundle is at
//! `$SALAD_BENCH_MODEL` (default `build/model-random`), a 196-frame 50-step
//! guided generation with decoding; first a 1024³ matmul, the machine's speed
//! at the time. Achieved GFLOP/s are printed against the
//! matmul FLOPs of `DenoiserConfig::matmul_flops` (criterion's "Gelem/s").

use burn::tensor::{Device, Distribution, Tensor};
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use salad::denoiser::{Conditioning, DenoiserConfig, NoControl, OneBatch};
use salad::pipeline::{GenerateRequest, Salad};
use std::time::Duration;

const TEXT_LEN: usize = 16;

// The allocator of the command line (see crate/src/bin/salad/main.rs).
#[global_allocator]
static ALLOC: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[allow(deprecated)]
fn devices() -> Vec<(&'static str, Device)> {
    vec![("flex", Device::flex()), ("ndarray", Device::ndarray())]
}

fn forward(c: &mut Criterion) {
    let mut g = c.benchmark_group("denoiser_forward");
    g.sample_size(10).measurement_time(Duration::from_secs(4));
    for (preset, cfg) in
        [("paper", DenoiserConfig::paper()), ("web", DenoiserConfig::web()), ("small", DenoiserConfig::small())]
    {
        for (backend, dev) in devices() {
            let net = cfg.init(&dev).expect("preset");
            for frames in [49, 16] {
                let z = Tensor::<4>::random([2, frames, 7, cfg.latent_dim], Distribution::Normal(0.0, 1.0), &dev);
                let cond = Conditioning {
                    text: Tensor::random([2, TEXT_LEN, cfg.text_dim], Distribution::Normal(0.0, 1.0), &dev),
                    text_lengths: vec![2, TEXT_LEN],
                    motion_lengths: vec![frames; 2],
                };
                let name = format!("{preset}/{backend}/b2_{frames}x7");
                let flops = 2.0 * cfg.matmul_flops(frames, TEXT_LEN);
                // Throughput in "elements" = FLOPs: criterion's Gelem/s is GFLOP/s.
                g.throughput(Throughput::Elements(flops as u64));
                g.bench_function(&name, |b| {
                    b.iter(|| net.forward(z.clone(), &[500, 500], &cond, &mut NoControl).into_data())
                });
                if backend == "flex" {
                    // The same forward as one batch of 2 (as every forward ran before 2026-12-18): the halves' gain.
                    let one = format!("{name}_one_batch");
                    g.bench_function(&one, |b| {
                        b.iter(|| net.forward(z.clone(), &[500, 500], &cond, &mut OneBatch(NoControl)).into_data())
                    });
                }
            }
        }
    }
    g.finish();
}

fn generation(c: &mut Criterion) {
    let dir = std::env::var("SALAD_BENCH_MODEL").unwrap_or_else(|_| "build/model-random".into());
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(dir);
    if !dir.join("model.json").exists() {
        eprintln!(
            "no bundle at {} (salad init-model --out build/model-random): generation benchmark not run",
            dir.display()
        );
        return;
    }
    let mut g = c.benchmark_group("generate");
    g.throughput(Throughput::Elements(1));
    g.sample_size(10).measurement_time(Duration::from_secs(30));
    for (backend, dev) in devices() {
        let salad = Salad::load_dir(&dir, &dev).expect("bundle");
        let r = GenerateRequest {
            prompt: "a person waves with the right hand".into(),
            frames: 196,
            steps: 50,
            guidance: salad::pipeline::DEFAULT_GUIDANCE,
            seed: 1,
        };
        g.bench_function(format!("{backend}/196_frames_50_steps"), |b| {
            b.iter(|| salad.generate(&r, &mut |_, _| true).expect("generation"))
        });
    }
    g.finish();
}

/// A 1024³ matmul on flex: the machine's speed at the time of the run, to set
/// beside shared/PERFORMANCE.md's 152 GFLOP/s (PyTorch with MKL); this VM's
/// speed drifts by tens of percent between hours.
fn reference(c: &mut Criterion) {
    let mut g = c.benchmark_group("reference");
    g.sample_size(20).measurement_time(Duration::from_secs(4));
    let dev = Device::flex();
    let a = Tensor::<2>::random([1024, 1024], Distribution::Normal(0.0, 1.0), &dev);
    let b = Tensor::<2>::random([1024, 1024], Distribution::Normal(0.0, 1.0), &dev);
    g.throughput(Throughput::Elements(2 * 1024 * 1024 * 1024));
    g.bench_function("flex/matmul_1024", |bch| bch.iter(|| a.clone().matmul(b.clone()).into_data()));
    g.finish();
}

criterion_group!(benches, reference, forward, generation);
criterion_main!(benches);
