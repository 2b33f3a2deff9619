//! The sampling loops of [`crate::pipeline`], made asynchronous for the
//! browser: the event loop runs between steps (progress, cancel), and tensors
//! are read back with `into_data_async` (WebGPU has no synchronous readback).
//!
//! The arithmetic is the pipeline's own (its `conditioning`, the denoiser, the
//! DDIM step, the VAE); the browser parity test checks it against native
//! `Salad::generate` / `Salad::edit` on the same bundle.

use crate::diffusion::Ddim;
use crate::editing::{EditController, HeatMap};
use crate::motion::{recover_from_ric, Features};
use crate::pipeline::{initial_noise, AttentionMap, EditRequest, GenerateRequest, Motion, Salad, SaladError};
use crate::skeleton::HUMANML3D_TOPOLOGY;
use crate::text::Tokens;
use burn::tensor::Tensor;

/// Told after every step; `Err(Cancelled)` stops the loop.
pub trait Ticker {
    #[allow(async_fn_in_trait)]
    async fn tick(&mut self, done: usize, total: usize) -> Result<(), SaladError>;
}

/// A host vector of a tensor, read asynchronously.
async fn read<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>, SaladError> {
    let data = t.into_data_async().await.map_err(|e| SaladError::Argument(format!("reading a result from the device failed: {e:?}")))?;
    data.convert::<f32>().into_vec::<f32>().map_err(|e| SaladError::Argument(format!("{e:?}")))
}

/// Latents to a motion: decode, denormalise, recover joints (the pipeline's `finish`).
async fn finish(s: &Salad, z: Tensor<4>, heat: Tensor<2>, tokens: &Tokens) -> Result<Motion, SaladError> {
    let t = z.dims()[1];
    let x = s.vae.decode(z)?;
    let raw = read(x).await?;
    let features = s.normalizer.denormalize(&Features { dim: s.normalizer.dim(), data: raw });
    let joints: Vec<f32> = recover_from_ric(&features, 22).iter().flatten().flatten().map(|&v| v as f32).collect();
    let [rows, l] = heat.dims();
    let h = read(heat).await?;
    let attention = attention_map(&h, rows, l, tokens, t);
    Ok(Motion { fps: 20.0, frames: features.frames(), joints, features: features.data, attention })
}

/// Token heat [T·7, L] to word heat [7][T][W] (the pipeline's `attention_map`).
fn attention_map(h: &[f32], rows: usize, l: usize, tokens: &Tokens, t: usize) -> AttentionMap {
    let words = tokens.words.clone();
    let w = words.len();
    let parts = HUMANML3D_TOPOLOGY.body_parts();
    let mut data = vec![0f32; parts.len() * t * w];
    for r in 0..rows.min(t * parts.len()) {
        let (frame, part) = (r / parts.len(), r % parts.len());
        for (k, word) in tokens.word_ids.iter().enumerate().take(l) {
            if let Some(word) = word {
                data[(part * t + frame) * w + *word as usize] += h[r * l + k];
            }
        }
    }
    AttentionMap { words, parts: parts.iter().map(|s| s.to_string()).collect(), frames: t, data }
}

/// `Salad::generate`, asynchronously.
pub async fn generate(s: &Salad, r: &GenerateRequest, ticker: &mut impl Ticker) -> Result<Motion, SaladError> {
    s.check(r)?;
    let tokens = s.text.tokenizer().encode(&r.prompt)?;
    let t = r.frames / 4;
    let noise = initial_noise(r.seed, t, s.vae.config.latent_dim, &s.device());
    let ddim = Ddim::new(s.schedule.clone(), r.steps).map_err(SaladError::Argument)?;
    let cond = s.conditioning(vec![s.text.tokenizer().unconditional(), tokens.clone()], t)?;
    let mut heat = HeatMap::default();
    let mut z = noise;
    let total = ddim.timesteps.len();
    for (i, &step) in ddim.timesteps.iter().enumerate() {
        let v = s.denoiser.forward(Tensor::cat(vec![z.clone(), z.clone()], 0), &[step, step], &cond, &mut heat);
        let mut vs = v.chunk(2, 0);
        let (vc, vu) = (vs.pop().unwrap(), vs.pop().unwrap());
        let guided = vu.clone() + (vc - vu) * r.guidance;
        z = ddim.step(guided, step, z);
        ticker.tick(i + 1, total).await?;
    }
    let heat = heat.sum.map(|h| h / heat.count.max(1) as f64).unwrap_or_else(|| Tensor::zeros([t * 7, tokens.len()], &z.device()));
    finish(s, z, heat, &tokens).await
}

/// `Salad::edit`, asynchronously: the source motion and its edit.
pub async fn edit(s: &Salad, r: &EditRequest, ticker: &mut impl Ticker) -> Result<(Motion, Motion), SaladError> {
    let g = &r.source;
    s.check(g)?;
    if !(0.0..=1.0).contains(&r.self_attn_fraction) {
        return Err(SaladError::Argument(format!("the self-attention fraction must be in [0, 1], got {}", r.self_attn_fraction)));
    }
    let src = s.text.tokenizer().encode(&g.prompt)?;
    let (cross, tgt) = s.plan(&src, &r.edit)?;
    let t = g.frames / 4;
    let ddim = Ddim::new(s.schedule.clone(), g.steps).map_err(SaladError::Argument)?;
    let uncond = s.text.tokenizer().unconditional();
    let cond = s.conditioning(vec![uncond.clone(), src.clone(), uncond, tgt.clone()], t)?;
    let noise = initial_noise(g.seed, t, s.vae.config.latent_dim, &s.device());
    let (mut zs, mut ze) = (noise.clone(), noise);
    let mut ctrl = EditController::new(cross, r.self_attn_fraction, g.steps);
    let guide = |v: Tensor<4>, u: Tensor<4>| u.clone() + (v - u) * g.guidance;
    for (i, &step) in ddim.timesteps.iter().enumerate() {
        ctrl.step = i;
        let x = Tensor::cat(vec![zs.clone(), zs.clone(), ze.clone(), ze.clone()], 0);
        let v = s.denoiser.forward(x, &[step; 4], &cond, &mut ctrl);
        let mut b = v.chunk(4, 0).into_iter();
        let (su, sc, eu, ec) = (b.next().unwrap(), b.next().unwrap(), b.next().unwrap(), b.next().unwrap());
        zs = ddim.step(guide(sc, su), step, zs);
        ze = ddim.step(guide(ec, eu), step, ze);
        ticker.tick(i + 1, g.steps).await?;
    }
    let n = ctrl.heat_count.max(1) as f64;
    let [hs, he] = ctrl.heat;
    let zero = || Tensor::zeros([t * 7, 1], &s.device());
    let source = finish(s, zs, hs.map(|h| h / n).unwrap_or_else(zero), &src).await?;
    let edited = finish(s, ze, he.map(|h| h / n).unwrap_or_else(zero), &tgt).await?;
    Ok((source, edited))
}
