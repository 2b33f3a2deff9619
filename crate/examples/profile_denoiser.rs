//! Where one denoiser forward spends its time: the whole forward (batch 2,
//! 49 × 7 latent tokens), one layer, and each of its sub-blocks timed alone.
//! `cargo run --release -p salad --example profile_denoiser -- [paper|web|small] [flex|ndarray] [forward]`
//! (`forward`: the whole forward only). `PROFILE_BATCH=1 RAYON_NUM_THREADS=1`
//! times the layer's parts for one guidance half on one core, as the
//! halves-apart forward runs them.
//! Plain timings (mean of repeats after one warm-up), not a benchmark: the
//! README's numbers come from `cargo bench -p salad --bench denoiser`.

use burn::tensor::activation;
use burn::tensor::{Device, Distribution, Tensor};
use salad::denoiser::layer::{LayerConfig, Masks};
use salad::denoiser::model::padding_mask;
use salad::denoiser::{AttnKind, AttnSite, Conditioning, DenoiserConfig, NoControl, OneBatch};
use std::time::Instant;

// The command line's allocator (crate/src/bin/salad/main.rs), so the numbers match it.
#[global_allocator]
static ALLOC: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// Median and fastest of `reps` runs after one warm-up: this VM's timings
/// drift, so compare rows by their minimum.
fn time(name: &str, reps: usize, mut f: impl FnMut()) {
    f();
    let mut ms: Vec<f64> = (0..reps)
        .map(|_| {
            let start = Instant::now();
            f();
            start.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    ms.sort_by(f64::total_cmp);
    println!("{name:<44} {:8.3} ms median {:8.3} ms min", ms[reps / 2], ms[0]);
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let cfg = DenoiserConfig::preset(args.first().map_or("paper", |s| s))?;
    #[allow(deprecated)]
    let dev = match args.get(1).map(|s| s.as_str()) {
        Some("ndarray") => Device::ndarray(),
        None | Some("flex") => Device::flex(),
        Some(b) => return Err(format!("unknown backend {b:?}: flex or ndarray").into()),
    };
    let (b, t, j, d, l) = (2, 49, 7, cfg.dim, 16);
    let normal = Distribution::Normal(0.0, 1.0);
    let net = cfg.init(&dev)?;
    let cond = Conditioning {
        text: Tensor::random([b, l, cfg.text_dim], normal, &dev),
        text_lengths: vec![2, l],
        motion_lengths: vec![t; 2],
    };
    let z = Tensor::<4>::random([b, t, j, cfg.latent_dim], normal, &dev);
    // Interleaved: this VM's speed drifts between minutes.
    for _ in 0..3 {
        time("forward (guidance halves side by side)", 10, || {
            net.forward(z.clone(), &[500, 500], &cond, &mut NoControl).into_data();
        });
        time("forward, one batch (not the halves apart)", 10, || {
            net.forward(z.clone(), &[500, 500], &cond, &mut OneBatch(NoControl)).into_data();
        });
    }

    if args.get(2).map(|s| s.as_str()) == Some("forward") {
        return Ok(());
    }
    // One guidance half as the halves-apart forward runs it: PROFILE_BATCH=1 RAYON_NUM_THREADS=1.
    let b: usize = std::env::var("PROFILE_BATCH").ok().and_then(|v| v.parse().ok()).unwrap_or(b);
    let layer = LayerConfig { dim: d, heads: cfg.heads, ff_dim: cfg.ff_dim, dropout: cfg.dropout }.init(&dev);
    let x = Tensor::<4>::random([b, t, j, d], normal, &dev);
    let memory = Tensor::<3>::random([b, l, d], normal, &dev);
    let emb = Tensor::<2>::random([b, d], normal, &dev);
    let text_lengths: Vec<usize> = (0..b).map(|i| if i == 0 && b > 1 { 2 } else { l }).collect();
    let masks = Masks {
        frames: Some(padding_mask(&vec![t; b], t, j, &dev)),
        text: Some(padding_mask(&text_lengths, l, 1, &dev)),
    };
    let reps = 30;
    time("one layer", reps, || {
        layer.forward(x.clone(), memory.clone(), emb.clone(), &masks, 0, &mut NoControl).into_data();
    });
    let site = |kind| AttnSite { kind, layer: 0 };
    let xt = x.clone().swap_dims(1, 2).reshape([b * j, t, d]);
    time("  temporal attention", reps, || {
        let m = masks.frames.clone();
        layer.temp_attn.forward(xt.clone(), xt.clone(), m, site(AttnKind::Temporal), &mut NoControl).into_data();
    });
    let xs = x.clone().reshape([b * t, j, d]);
    time("  skeletal attention", reps, || {
        layer.skel_attn.forward(xs.clone(), xs.clone(), None, site(AttnKind::Skeletal), &mut NoControl).into_data();
    });
    let xc = x.clone().reshape([b, t * j, d]);
    time("  cross-attention", reps, || {
        let m = masks.text.clone();
        layer.cross_attn.forward(xc.clone(), memory.clone(), m, site(AttnKind::Cross), &mut NoControl).into_data();
    });
    let ffn = |x: Tensor<4>, gelu: fn(Tensor<4>) -> Tensor<4>| {
        layer.ffn2.forward(gelu(layer.ffn1.forward(layer.ffn_norm.forward(x))))
    };
    time("  feed-forward (salad::nn::gelu)", reps, || {
        ffn(x.clone(), salad::nn::gelu).into_data();
    });
    time("  feed-forward (burn's gelu)", reps, || {
        ffn(x.clone(), activation::gelu).into_data();
    });
    time(&format!("  linear {d} -> {} alone", cfg.ff_dim), reps, || {
        layer.ffn1.forward(x.clone()).into_data();
    });
    time(&format!("  linear {d} -> {d} alone"), reps, || {
        layer.temp_attn.wq.forward(x.clone()).into_data();
    });
    time("  layer norm alone", reps, || {
        layer.ffn_norm.forward(x.clone()).into_data();
    });
    Ok(())
}
