//! The hand-written gradients against burn's autodiff of the same network.

use super::attention::{self, Groups, Rows};
use super::ops::{self, DropMask};
use super::{loss_and_grads, Batch};
use crate::denoiser::data::frame_mask;
use crate::denoiser::{Conditioning, Denoiser, DenoiserConfig, NoControl};
use burn::module::{Module, ModuleVisitor, Param, ParamId};
use burn::optim::GradientsParams;
use burn::tensor::{Device, Distribution, Tensor, TensorData};

pub(super) fn random(len: usize, seed: u64) -> Vec<f32> {
    // A fixed LCG: the values only need to be varied and repeatable.
    let mut s = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    (0..len)
        .map(|_| {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((s >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        })
        .collect()
}

struct Ids(Vec<(ParamId, Vec<usize>)>);

impl ModuleVisitor for Ids {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        self.0.push((param.id, param.val().dims().to_vec()));
    }
}

fn grad_values<const D: usize>(g: &GradientsParams, id: ParamId) -> Vec<f32> {
    g.get::<D>(id).expect("a gradient for every parameter").into_data().try_to_vec::<f32>().unwrap()
}

pub(super) fn values(g: &GradientsParams, id: ParamId, rank: usize) -> Vec<f32> {
    match rank {
        1 => grad_values::<1>(g, id),
        2 => grad_values::<2>(g, id),
        3 => grad_values::<3>(g, id),
        r => panic!("rank {r} parameter"),
    }
}

/// Asserts that `got` holds every parameter's gradient of `model` within 10⁻⁴ of
/// `want`, relative to the largest of that parameter (at least `floor`).
pub(super) fn assert_grads_match<M: Module>(model: &M, got: &GradientsParams, want: &GradientsParams, floor: f32) {
    let mut ids = Ids(vec![]);
    model.visit(&mut ids);
    assert!(ids.0.len() > 60, "{} parameters", ids.0.len());
    let mut worst = (0f32, String::new());
    for (id, dims) in &ids.0 {
        let (g, w) = (values(got, *id, dims.len()), values(want, *id, dims.len()));
        assert_eq!(g.len(), w.len());
        let scale = w.iter().fold(0f32, |m, v| m.max(v.abs())).max(floor);
        for (a, e) in g.iter().zip(&w) {
            let err = (a - e).abs() / scale;
            if err > worst.0 {
                worst = (err, format!("{dims:?}: {a} vs {e}"));
            }
        }
    }
    assert!(worst.0 < 1e-4, "largest relative gradient difference {} at {}", worst.0, worst.1);
}

/// burn's loss and gradients, as `denoiser::train::loss` computes them.
fn burn_step(model: &Denoiser, batch: &Batch, c: usize, dev: &Device) -> (f64, GradientsParams) {
    let b = batch.steps.len();
    let t = batch.frames;
    let x = Tensor::<4>::from_data(TensorData::new(batch.x.to_vec(), [b, t, 7, c]), dev);
    let target = Tensor::<4>::from_data(TensorData::new(batch.target.to_vec(), [b, t, 7, c]), dev);
    let l = batch.text.len() / (b * 384);
    let cond = Conditioning {
        text: Tensor::from_data(TensorData::new(batch.text.to_vec(), [b, l, 384]), dev),
        text_lengths: batch.text_lengths.to_vec(),
        motion_lengths: batch.motion_lengths.to_vec(),
    };
    let mask = frame_mask(batch.motion_lengths, t, dev);
    let pred = model.forward(x, batch.steps, &cond, &mut NoControl) * mask.clone();
    let valid: usize = batch.motion_lengths.iter().sum::<usize>() * 7 * c;
    let loss = (pred - target * mask).powi_scalar(2).sum() / valid as f64;
    let v = loss.clone().into_scalar::<f32>() as f64;
    (v, GradientsParams::from_grads(loss.backward(), model))
}

/// Loss and gradients of `cfg` (no dropout) on a batch of three motions of
/// `t` latent frames (lengths `t`, `t − 2`, `t − 1`) and 6 text tokens.
fn check_against_burn(cfg: DenoiserConfig, t: usize, motion_lengths: &[usize]) {
    let dev = Device::flex().autodiff();
    let model = cfg.init(&dev).unwrap();
    let (b, l, c) = (3, 6, cfg.latent_dim);
    let (x, target, text) = (random(b * t * 7 * c, 1), random(b * t * 7 * c, 2), random(b * l * 384, 3));
    let batch = Batch {
        x: &x,
        target: &target,
        steps: &[3, 500, 999],
        text: &text,
        text_lengths: &[6, 2, 4],
        motion_lengths,
        frames: t,
    };
    let (want_loss, want) = burn_step(&model, &batch, c, &dev);
    let (loss, got) = loss_and_grads(&model, &batch, 7, &Device::flex()).unwrap();
    assert!((loss - want_loss).abs() < 1e-5 * want_loss.abs().max(1.0), "loss {loss} vs burn's {want_loss}");
    assert_grads_match(&model, &got, &want, 1e-3);
}

#[test]
fn denoiser_gradients_match_burn_autodiff() {
    check_against_burn(DenoiserConfig { dropout: 0.0, ..DenoiserConfig::small() }, 5, &[5, 3, 4]);
}

/// Three layers of width 32 and 4 heads of 8; 20 frames take the temporal
/// attention's transposed-key path.
#[test]
fn denoiser_gradients_match_burn_autodiff_narrow_and_long() {
    let cfg = DenoiserConfig { dim: 32, heads: 4, ff_dim: 64, layers: 3, dropout: 0.0, ..DenoiserConfig::paper() };
    check_against_burn(cfg.clone(), 20, &[20, 18, 19]);
    check_against_burn(cfg, 12, &[10, 8, 12]);
}

#[test]
fn attention_gradients_match_burn_autodiff() {
    // 5 queries over 4 of 6 keys (the rest padding; the loops), then 20 over 10 of 12 (the GEMMs).
    check_attention(5, 6, 4, None);
    check_attention(5, 6, 4, DropMask::new(0.2, 8));
    check_attention(20, 12, 10, None);
    check_attention(20, 12, 10, DropMask::new(0.2, 9));
}

/// One group of `lq` queries over the first `valid` of `lk` keys, 2 heads of 8.
fn check_attention(lq: usize, lk: usize, valid: usize, drop: Option<DropMask>) {
    let dev = Device::flex().autodiff();
    let (h, d) = (2, 16);
    let (q, k, v, dout) = (random(lq * d, 4), random(lk * d, 5), random(lk * d, 6), random(lq * d, 7));
    let groups =
        Groups::new(vec![Rows { start: 0, stride: 1, len: lq }], vec![Rows { start: 0, stride: 1, len: valid }], h);
    let (out, tape) = attention::forward(&q, &k, &v, d, h, &groups, drop);
    let (dq, dk, dv) = attention::backward(&dout, &q, &k, &v, d, h, &groups, &tape);

    let tensor =
        |x: &[f32], l: usize| Tensor::<3>::from_data(TensorData::new(x.to_vec(), [1, l, d]), &dev).require_grad();
    let (tq, tk, tv) = (tensor(&q, lq), tensor(&k, lk), tensor(&v, lk));
    let heads = |x: Tensor<3>, l: usize| x.reshape([1, l, h, d / h]).swap_dims(1, 2);
    let mask: Vec<f32> = (0..lk).map(|i| if i < valid { 0.0 } else { -1e9 }).collect();
    let mask = Tensor::<4>::from_data(TensorData::new(mask, [1, 1, 1, lk]), &dev);
    let scores = heads(tq.clone(), lq).matmul(heads(tk.clone(), lk).swap_dims(2, 3)) / ((d / h) as f64).sqrt();
    let mut w = burn::tensor::activation::softmax(scores + mask, 3);
    if let Some(m) = drop {
        // The same mask as the kernel's: factor of weight (head, query, key) at its index over valid keys.
        let f: Vec<f32> = (0..h * lq * lk)
            .map(|i| {
                let (hq, key) = (i / lk, i % lk);
                if key < valid {
                    m.factor(hq * valid + key)
                } else {
                    0.0
                }
            })
            .collect();
        w = w * Tensor::<4>::from_data(TensorData::new(f, [1, h, lq, lk]), &dev);
    }
    let o = w.matmul(heads(tv.clone(), lk)).swap_dims(1, 2).reshape([1, lq, d]);
    let want_out = o.clone().into_data().try_to_vec::<f32>().unwrap();
    let g = (o * Tensor::<3>::from_data(TensorData::new(dout, [1, lq, d]), &dev)).sum().backward();
    let grad = |t: &Tensor<3>| t.grad(&g).unwrap().into_data().try_to_vec::<f32>().unwrap();
    for (name, got, want) in
        [("out", out, want_out), ("dq", dq, grad(&tq)), ("dk", dk, grad(&tk)), ("dv", dv, grad(&tv))]
    {
        let err = got.iter().zip(&want).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
        assert!(err <= 1e-5, "{name} ({lq} × {lk}): max abs difference {err}");
    }
}

#[test]
fn layer_norm_gelu_and_film_gradients_match_burn_autodiff() {
    let dev = Device::flex().autodiff();
    let (rows, d) = (7, 16);
    let (x, gamma, beta, dy) = (random(rows * d, 8), random(d, 9), random(d, 10), random(rows * d, 11));
    let (y, xhat, rstd) = ops::layer_norm(&x, &gamma, &beta, d);
    let (mut dx, mut gg, mut gb) = (vec![0f32; rows * d], vec![0f32; d], vec![0f32; d]);
    ops::layer_norm_backward(&dy, &xhat, &rstd, &gamma, d, &mut dx, &mut gg, &mut gb);
    let gelu_y = ops::gelu(&x);
    let mut dgelu = dy.clone();
    let gelu_again = ops::gelu_with_backward(&mut dgelu, &x);
    assert_eq!(gelu_again, gelu_y);

    let tx = Tensor::<2>::from_data(TensorData::new(x.clone(), [rows, d]), &dev).require_grad();
    let tg = Tensor::<1>::from_data(TensorData::new(gamma, [d]), &dev).require_grad();
    let tb = Tensor::<1>::from_data(TensorData::new(beta, [d]), &dev).require_grad();
    let mean = tx.clone().mean_dim(1);
    let centred = tx.clone() - mean;
    let var = centred.clone().powi_scalar(2).mean_dim(1);
    let ln = centred / (var + 1e-5).sqrt() * tg.clone().unsqueeze::<2>() + tb.clone().unsqueeze::<2>();
    let tdy = Tensor::<2>::from_data(TensorData::new(dy.clone(), [rows, d]), &dev);
    let want_y = ln.clone().into_data().try_to_vec::<f32>().unwrap();
    let g = (ln * tdy.clone()).sum().backward();
    let tx2 = Tensor::<2>::from_data(TensorData::new(x, [rows, d]), &dev).require_grad();
    let ge = burn::tensor::activation::gelu(tx2.clone());
    let want_gelu = ge.clone().into_data().try_to_vec::<f32>().unwrap();
    let g2 = (ge * tdy).sum().backward();
    let v1 = |t: &Tensor<1>| t.grad(&g).unwrap().into_data().try_to_vec::<f32>().unwrap();
    let v2 = |t: &Tensor<2>, g: &burn::tensor::Gradients| t.grad(g).unwrap().into_data().try_to_vec::<f32>().unwrap();
    for (name, got, want) in [
        ("layer norm", y, want_y),
        ("layer norm dx", dx, v2(&tx, &g)),
        ("dγ", gg, v1(&tg)),
        ("dβ", gb, v1(&tb)),
        ("gelu", gelu_y, want_gelu),
        ("gelu dx", dgelu, v2(&tx2, &g2)),
    ] {
        let err = got.iter().zip(&want).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
        assert!(err <= 1e-5, "{name}: max abs difference {err}");
    }
}

#[test]
fn dropout_masks_are_repeatable_and_drop_the_rate() {
    let m = DropMask::new(0.1, 42).unwrap();
    let mut x = vec![1f32; 100_000];
    m.apply(&mut x);
    let kept = x.iter().filter(|v| **v > 0.0).count() as f64 / x.len() as f64;
    assert!((kept - 0.9).abs() < 0.005, "kept {kept}");
    assert!(x.iter().all(|v| *v == 0.0 || (*v - 1.0 / 0.9).abs() < 1e-6));
    let mut again = vec![1f32; 100_000];
    m.apply(&mut again);
    assert_eq!(x, again);
    assert!(DropMask::new(0.0, 1).is_none());
}

#[test]
fn bad_batches_are_errors() {
    let dev = Device::flex();
    let cfg = DenoiserConfig::small();
    let model = cfg.init(&dev).unwrap();
    let x = Tensor::<1>::random([2 * 3 * 7 * 32], Distribution::Normal(0.0, 1.0), &dev)
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
    let text = vec![0f32; 2 * 4 * 384];
    let batch = |motion: &'static [usize], texts: &'static [usize]| Batch {
        x: &x,
        target: &x,
        steps: &[1, 2],
        text: &text,
        text_lengths: texts,
        motion_lengths: motion,
        frames: 3,
    };
    for (m, t) in [
        (&[3usize, 4][..], &[1usize, 1][..]),
        (&[0, 3], &[1, 1]),
        (&[3, 3], &[0, 2]),
        (&[3, 3], &[5, 1]),
        (&[3], &[1, 1]),
    ] {
        let err = loss_and_grads(&model, &batch(m, t), 0, &dev).err();
        assert!(matches!(err, Some(super::BackpropError::Batch(_))), "{m:?} {t:?}: {err:?}");
    }
    assert!(loss_and_grads(&model, &batch(&[3, 2], &[4, 1]), 0, &dev).is_ok());
}

/// Same weights, batch and seed: the same loss and gradients to the bit, with dropout on
/// (the block sums are added in order, not in the order the cores finish).
#[test]
fn a_step_is_deterministic() {
    let dev = Device::flex().autodiff();
    let model = DenoiserConfig::small().init(&dev).unwrap();
    let (b, t, l) = (4, 24, 6);
    let (x, target, text) = (random(b * t * 7 * 32, 1), random(b * t * 7 * 32, 2), random(b * l * 384, 3));
    let batch = Batch {
        x: &x,
        target: &target,
        steps: &[1, 2, 3, 4],
        text: &text,
        text_lengths: &[6, 2, 4, 5],
        motion_lengths: &[24, 20, 17, 9],
        frames: t,
    };
    let run = || loss_and_grads(&model, &batch, 11, &Device::flex()).unwrap();
    let ((l1, g1), (l2, g2)) = (run(), run());
    assert_eq!(l1.to_bits(), l2.to_bits());
    let mut ids = Ids(vec![]);
    model.visit(&mut ids);
    for (id, dims) in &ids.0 {
        assert_eq!(values(&g1, *id, dims.len()), values(&g2, *id, dims.len()), "{dims:?}");
    }
    // Another dropout seed gives another loss.
    let (l3, _) = loss_and_grads(&model, &batch, 12, &Device::flex()).unwrap();
    assert_ne!(l1, l3);
}
