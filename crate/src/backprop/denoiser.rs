//! The denoiser's training loss and its gradients in one hand-written
//! forward and backward: the same network as `denoiser::model`, the same
//! v-prediction loss as `denoiser::train`, the gradients handed to burn's
//! optimiser by parameter id.

use super::attention::{Groups, Rows};
use super::layer::{Ctx, LayerParams, LayerTape};
use super::ops;
use super::params::{Lin, Norm};
use super::BackpropError;
use crate::denoiser::embedding::{positional_encoding, TimestepEmbedding};
use crate::denoiser::Denoiser;
use burn::optim::GradientsParams;
use burn::tensor::Device;

/// One training batch as plain buffers.
pub struct Batch<'a> {
    /// Noised latents x_t, [B, T, 7, C].
    pub x: &'a [f32],
    /// The v-prediction target, [B, T, 7, C].
    pub target: &'a [f32],
    pub steps: &'a [usize],
    /// Text token features [B, L, text_dim].
    pub text: &'a [f32],
    pub text_lengths: &'a [usize],
    /// Latent frames per motion (≤ T).
    pub motion_lengths: &'a [usize],
    pub frames: usize,
}

struct Net {
    input1: Lin,
    input2: Lin,
    t1: Lin,
    t2: Lin,
    word_emb: Lin,
    layers: Vec<LayerParams>,
    skips: Vec<Lin>,
    out_norm: Norm,
    out1: Lin,
    out2: Lin,
}

impl Net {
    fn of(m: &Denoiser) -> Self {
        let mut layers: Vec<LayerParams> = m.input_blocks.iter().map(LayerParams::of).collect();
        layers.push(LayerParams::of(&m.middle));
        layers.extend(m.output_blocks.iter().map(LayerParams::of));
        Net {
            input1: Lin::of(&m.input1),
            input2: Lin::of(&m.input2),
            t1: Lin::of(&m.timestep.linear1),
            t2: Lin::of(&m.timestep.linear2),
            word_emb: Lin::of(&m.word_emb),
            layers,
            skips: m.skips.iter().map(Lin::of).collect(),
            out_norm: Norm::of(&m.out_norm),
            out1: Lin::of(&m.out1),
            out2: Lin::of(&m.out2),
        }
    }

    fn register(self, grads: &mut GradientsParams, device: &Device) {
        for l in [self.input1, self.input2, self.t1, self.t2, self.word_emb, self.out1, self.out2] {
            l.register(grads, device);
        }
        self.skips.into_iter().for_each(|l| l.register(grads, device));
        self.layers.into_iter().for_each(|l| l.register(grads, device));
        self.out_norm.register(grads, device);
    }
}

/// `y = [x | s] · w + b` without the concatenation: w's top half meets x, its bottom half s.
fn skip_forward(l: &Lin, x: &[f32], s: &[f32]) -> Vec<f32> {
    let (d, o) = (l.i / 2, l.o);
    let rows = x.len() / d;
    let mut y = ops::linear(x, &l.w[..d * o], &l.b, rows, d, o);
    ops::matmul(&mut y, s, &l.w[d * o..], rows, d, o, false, false, true);
    y
}

/// The backward of [`skip_forward`]: (dx, ds).
fn skip_backward(l: &mut Lin, dy: &[f32], x: &[f32], s: &[f32]) -> (Vec<f32>, Vec<f32>) {
    let (d, o) = (l.i / 2, l.o);
    let rows = x.len() / d;
    let (top, bottom) = l.gw.split_at_mut(d * o);
    ops::matmul(top, x, dy, d, rows, o, true, false, true);
    ops::matmul(bottom, s, dy, d, rows, o, true, false, true);
    ops::col_sum_acc(&mut l.gb, dy, o);
    let (mut dx, mut ds) = (vec![0f32; rows * d], vec![0f32; rows * d]);
    ops::matmul(&mut dx, dy, &l.w[..d * o], rows, o, d, false, true, false);
    ops::matmul(&mut ds, dy, &l.w[d * o..], rows, o, d, false, true, false);
    (dx, ds)
}

/// The v-prediction loss of `batch` (mean squared error over the valid
/// frames) and the gradient of every parameter of `model`, on `grad_device`
/// (the inner device of the model's autodiff device). Dropout follows the
/// model's rates, its masks drawn from `seed`.
pub fn loss_and_grads(
    model: &Denoiser,
    batch: &Batch,
    seed: u64,
    grad_device: &Device,
) -> Result<(f64, GradientsParams), BackpropError> {
    let mut net = Net::of(model);
    let (c, d) = (net.input1.i, net.input1.o);
    let heads = model.middle.temp_attn.heads;
    let (b, t, j) = (batch.steps.len(), batch.frames, 7);
    let (per, n) = (t * j, b * t * j);
    let text_dim = net.word_emb.i;
    check(batch, b, n * c, text_dim)?;
    let l = batch.text.len() / (b * text_dim);

    // Timestep embedding and the text memory (valid tokens only).
    let sinusoid = TimestepEmbedding::sinusoid(batch.steps, net.t1.i);
    let e1 = net.t1.forward(&sinusoid);
    let se1 = ops::silu(&e1);
    let emb = net.t2.forward(&se1);
    let mut text_rows = Vec::new();
    let mut cross_keys = Vec::with_capacity(b);
    for (i, &len) in batch.text_lengths.iter().enumerate() {
        cross_keys.push(Rows { start: text_rows.len() / text_dim, stride: 1, len });
        text_rows.extend_from_slice(&batch.text[(i * l) * text_dim..(i * l + len) * text_dim]);
    }
    let memory = net.word_emb.forward(&text_rows);

    let groups = [
        Groups::new(
            (0..b * j).map(|g| Rows { start: (g / j) * per + g % j, stride: j, len: t }).collect(),
            (0..b * j)
                .map(|g| Rows { start: (g / j) * per + g % j, stride: j, len: batch.motion_lengths[g / j] })
                .collect(),
            heads,
        ),
        Groups::new(
            (0..b * t).map(|g| Rows { start: g * j, stride: 1, len: j }).collect(),
            (0..b * t).map(|g| Rows { start: g * j, stride: 1, len: j }).collect(),
            heads,
        ),
        Groups::new((0..b).map(|i| Rows { start: i * per, stride: 1, len: per }).collect(), cross_keys, heads),
    ];
    let mut ctx = Ctx::new(d, heads, per, model.pos_dropout.prob, groups, ops::silu(&emb), seed);

    // Embedding: Linear, ReLU, Linear, + positions, dropout.
    let mut r1 = net.input1.forward(batch.x);
    ops::relu(&mut r1);
    let mut x = net.input2.forward(&r1);
    let pe = positional_encoding(per, d, &Device::flex()).into_data().try_into_vec::<f32>().expect("f32");
    ops::par_rows(&mut x, d, |row, v| {
        v.chunks_exact_mut(d).enumerate().for_each(|(i, r)| {
            let p = &pe[((row + i) % per) * d..][..d];
            r.iter_mut().zip(p).for_each(|(x, p)| *x += p)
        })
    });
    let pos_drop = ctx.mask();
    if let Some(m) = pos_drop {
        m.apply(&mut x);
    }

    // The skip transformer: input half, middle, output half.
    let half = net.skips.len();
    let mut tapes: Vec<LayerTape> = Vec::with_capacity(net.layers.len());
    let mut skip_in: Vec<Vec<f32>> = Vec::with_capacity(half);
    let mut skip_saved: Vec<(Vec<f32>, Vec<f32>)> = Vec::with_capacity(half);
    for i in 0..net.layers.len() {
        if i > half {
            let s = skip_in.pop().expect("one skip per output block");
            let y = skip_forward(&net.skips[i - half - 1], &x, &s);
            skip_saved.push((std::mem::replace(&mut x, y), s));
        }
        tapes.push(net.layers[i].forward(&mut x, &memory, &mut ctx));
        if i < half {
            skip_in.push(x.clone());
        }
    }

    // Output: LayerNorm, Linear, ReLU, Linear; the masked MSE and its gradient.
    let (a_out, out_tape) = net.out_norm.forward(&x);
    drop(x);
    let mut r_out = net.out1.forward(&a_out);
    ops::relu(&mut r_out);
    let pred = net.out2.forward(&r_out);
    let valid: usize = batch.motion_lengths.iter().sum::<usize>() * j * c;
    let (mut loss, mut dpred) = (0f64, vec![0f32; n * c]);
    for row in 0..n {
        if (row % per) / j < batch.motion_lengths[row / per] {
            for k in row * c..(row + 1) * c {
                let e = pred[k] - batch.target[k];
                loss += (e * e) as f64;
                dpred[k] = 2.0 * e / valid as f32;
            }
        }
    }
    let loss = loss / valid as f64;

    // Backward.
    let mut dr = net.out2.backward(&dpred, &r_out, true).expect("dx");
    ops::relu_backward(&mut dr, &r_out);
    let da = net.out1.backward(&dr, &a_out, true).expect("dx");
    let mut dx = vec![0f32; n * d];
    net.out_norm.backward(&da, &out_tape, &mut dx);
    let (mut dmemory, mut dsilu) = (vec![0f32; memory.len()], vec![0f32; b * d]);
    let mut dskips: Vec<Vec<f32>> = Vec::with_capacity(half);
    for i in (0..net.layers.len()).rev() {
        let tape = tapes.pop().expect("one tape per layer");
        if i < half {
            ops::add_assign(&mut dx, &dskips.pop().expect("one skip gradient per input block"));
        }
        net.layers[i].backward(&mut dx, tape, &mut dmemory, &mut dsilu, &ctx);
        if i > half {
            let (xs, s) = skip_saved.pop().expect("saved skip inputs");
            let (dprev, ds) = skip_backward(&mut net.skips[i - half - 1], &dx, &xs, &s);
            dx = dprev;
            dskips.push(ds);
        }
    }
    if let Some(m) = pos_drop {
        m.apply(&mut dx);
    }
    let mut dr1 = net.input2.backward(&dx, &r1, true).expect("dx");
    ops::relu_backward(&mut dr1, &r1);
    net.input1.backward(&dr1, batch.x, false);
    net.word_emb.backward(&dmemory, &text_rows, false);
    let demb = ops::silu_backward(&dsilu, &emb);
    let dse1 = net.t2.backward(&demb, &se1, true).expect("dx");
    net.t1.backward(&ops::silu_backward(&dse1, &e1), &sinusoid, false);

    let mut grads = GradientsParams::new();
    net.register(&mut grads, grad_device);
    Ok((loss, grads))
}

fn check(batch: &Batch, b: usize, latent: usize, text_dim: usize) -> Result<(), BackpropError> {
    let bad = |what: String| Err(BackpropError::Batch(what));
    if b == 0 || batch.frames == 0 {
        return bad("an empty batch".into());
    }
    if batch.x.len() != latent || batch.target.len() != latent {
        return bad(format!("latents of {} and {} values for {latent}", batch.x.len(), batch.target.len()));
    }
    if batch.motion_lengths.len() != b || batch.text_lengths.len() != b {
        return bad(format!(
            "{b} timesteps but {} motion and {} text lengths",
            batch.motion_lengths.len(),
            batch.text_lengths.len()
        ));
    }
    if !batch.text.len().is_multiple_of(b * text_dim) || batch.text.is_empty() {
        return bad(format!("text features of {} values for batch {b} × {text_dim} channels", batch.text.len()));
    }
    let l = batch.text.len() / (b * text_dim);
    if let Some(&len) = batch.motion_lengths.iter().find(|&&m| m == 0 || m > batch.frames) {
        return bad(format!("motion length {len} outside 1..={}", batch.frames));
    }
    if let Some(&len) = batch.text_lengths.iter().find(|&&m| m == 0 || m > l) {
        return bad(format!("text length {len} outside 1..={l}"));
    }
    Ok(())
}
