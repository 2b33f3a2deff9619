//! The VAE's training step by hand: forward, the loss of `vae::loss`, and the
//! backward, on `[B, T, J, C]` buffers.
//!
//! Every STConv is one product `u · [Θ1 + W_c | Θ2 | W_k …]` of the block's
//! input with its taps side by side; the skeleton's mean over neighbours, the
//! time shifts of the taps, pooling and unpooling are cheap mixes of its
//! output rows. burn's autodiff of the same network ran its many small
//! element-wise ops and copies one by one (3.3× the official PyTorch step).
//! Gradients are checked against burn's autodiff in `tests_vae.rs`.

use super::ops::{self, DropMask};
use super::params::{values, Lin};
use super::BackpropError;
use crate::motion::Layout;
use crate::nn::wide_simd;
use crate::vae::conv::{ResStConv, StConv};
use crate::vae::joints::Mlp;
use crate::vae::loss::{LossValues, LossWeights};
use crate::vae::Vae;
use burn::module::ParamId;
use burn::optim::GradientsParams;
use burn::tensor::{Device, Tensor, TensorData};
use rayon::prelude::*;

/// One training batch: normalised windows `x [B, N, D]` and the posterior
/// noise `eps [B, N/4, P, C]`, drawn by the caller.
pub struct VaeBatch<'a> {
    pub x: &'a [f32],
    pub batch: usize,
    pub frames: usize,
    pub eps: &'a [f32],
    /// Seeds the dropout masks (recomputed in the backward, never stored).
    pub dropout_seed: u64,
}

/// The loss terms and every parameter's gradient (registered on `device`).
pub fn loss_and_grads(
    model: &Vae,
    b: &VaeBatch,
    weights: &LossWeights,
    joints: usize,
    device: &Device,
) -> Result<(LossValues, GradientsParams), BackpropError> {
    let d = model.feature_dim();
    let c = model.config.latent_dim;
    let p = model.body_parts();
    let n = b.frames;
    if n == 0 || !n.is_multiple_of(4) || b.x.len() != b.batch * n * d || b.eps.len() != b.batch * (n / 4) * p * c {
        return Err(BackpropError::Batch(format!(
            "VAE batch of {} values for [{}, {n}, {d}] and noise of {} for [_, {}, {p}, {c}]",
            b.x.len(),
            b.batch,
            b.eps.len(),
            n / 4
        )));
    }
    let mut net = Net::of(model);
    let values = net.step(b, weights, joints);
    let mut grads = GradientsParams::new();
    net.register(&mut grads, device);
    Ok((values, grads))
}

/// Shape of one `[B, T, J, C]` activation.
#[derive(Clone, Copy)]
struct Shape {
    b: usize,
    t: usize,
    j: usize,
    c: usize,
}

impl Shape {
    fn rows(&self) -> usize {
        self.b * self.t * self.j
    }
    fn len(&self) -> usize {
        self.rows() * self.c
    }
}

/// `Linear → GELU → Linear` of one joint.
struct Mlp2 {
    fc1: Lin,
    fc2: Lin,
}

impl Mlp2 {
    fn of(m: &Mlp) -> Self {
        Mlp2 { fc1: Lin::of(&m.fc1), fc2: Lin::of(&m.fc2) }
    }

    /// The output and what the backward reads (input, pre-activation, activation).
    fn forward(&self, x: Vec<f32>) -> (Vec<f32>, [Vec<f32>; 3]) {
        let h = self.fc1.forward(&x);
        let a = ops::gelu(&h);
        (self.fc2.forward(&a), [x, h, a])
    }

    fn backward(&mut self, dy: &[f32], tape: &[Vec<f32>; 3], want_dx: bool) -> Option<Vec<f32>> {
        let [x, h, a] = tape;
        let mut da = self.fc2.backward(dy, a, true).expect("asked for dx");
        ops::gelu_with_backward(&mut da, h);
        self.fc1.backward(&da, x, want_dx)
    }
}

/// An STConv with its taps side by side: `[C, (K+1)·C]`, block 0 = Θ1 plus
/// the centre tap, block 1 = Θ2, then the other taps in order.
struct Conv {
    theta1: Lin,
    theta2: Lin,
    /// Conv1d bias and the weight's `[C_out, C_in, K]` and bias's gradients.
    bias: Vec<f32>,
    gw: Vec<f32>,
    gbias: Vec<f32>,
    ids: (ParamId, Option<ParamId>),
    /// Row-normalised adjacency `[J, J]`.
    adj: Vec<f32>,
    k: usize,
    c: usize,
    cat: Vec<f32>,
}

impl Conv {
    fn of(s: &StConv) -> Self {
        let conv = &s.temp.conv;
        let [c, _, k] = conv.weight.val().dims();
        let w = values(conv.weight.val());
        let bias = conv.bias.as_ref().map_or(vec![0.0; c], |b| values(b.val()));
        let theta1 = Lin::of(&s.skel.theta1);
        let theta2 = Lin::of(&s.skel.theta2);
        let blocks = k + 1;
        let centre = (k - 1) / 2;
        let mut cat = vec![0f32; c * blocks * c];
        for i in 0..c {
            let row = &mut cat[i * blocks * c..(i + 1) * blocks * c];
            for o in 0..c {
                row[o] = theta1.w[i * c + o] + w[(o * c + i) * k + centre];
                row[c + o] = theta2.w[i * c + o];
            }
            for (slot, tap) in (0..k).filter(|&t| t != centre).enumerate() {
                for o in 0..c {
                    row[(2 + slot) * c + o] = w[(o * c + i) * k + tap];
                }
            }
        }
        Conv {
            gw: vec![0.0; w.len()],
            gbias: vec![0.0; c],
            ids: (conv.weight.id, conv.bias.as_ref().map(|b| b.id)),
            adj: values(s.skel.adjacency.clone()),
            theta1,
            theta2,
            bias,
            k,
            c,
            cat,
        }
    }

    /// Tap k of the block layout: its offset in time (`t + k - K/2`).
    fn taps(&self) -> Vec<(usize, isize)> {
        let centre = (self.k - 1) / 2;
        (0..self.k).filter(|&t| t != centre).enumerate().map(|(s, t)| (2 + s, t as isize - centre as isize)).collect()
    }

    fn forward(&self, u: &[f32], s: Shape) -> Vec<f32> {
        let (c, w) = (self.c, (self.k + 1) * self.c);
        let mut y = vec![0f32; s.rows() * w];
        ops::matmul(&mut y, u, &self.cat, s.rows(), c, w, false, false, false);
        let bias: Vec<f32> = (0..c).map(|o| self.theta1.b[o] + self.theta2.b[o] + self.bias[o]).collect();
        let taps = self.taps();
        let frame = s.j * c;
        let mut out = vec![0f32; s.len()];
        out.par_chunks_mut(frame).enumerate().for_each(|(bt, o)| {
            wide_simd(|| {
                let t = bt % s.t;
                let yf = |tt: usize| &y[(bt - t + tt) * s.j * w..(bt - t + tt + 1) * s.j * w];
                let here = yf(t);
                for j in 0..s.j {
                    let oj = &mut o[j * c..(j + 1) * c];
                    oj.copy_from_slice(&bias);
                    oj.iter_mut().zip(&here[j * w..j * w + c]).for_each(|(o, v)| *o += v);
                    for n in 0..s.j {
                        let a = self.adj[j * s.j + n];
                        if a != 0.0 {
                            oj.iter_mut().zip(&here[n * w + c..n * w + 2 * c]).for_each(|(o, v)| *o += a * v);
                        }
                    }
                    for &(blk, dt) in &taps {
                        let tt = t as isize + dt;
                        if tt >= 0 && (tt as usize) < s.t {
                            let src = &yf(tt as usize)[j * w + blk * c..j * w + (blk + 1) * c];
                            oj.iter_mut().zip(src).for_each(|(o, v)| *o += v);
                        }
                    }
                }
            })
        });
        out
    }

    /// Accumulates the parameter gradients; returns the input's.
    fn backward(&mut self, dout: &[f32], u: &[f32], s: Shape) -> Vec<f32> {
        let (c, w) = (self.c, (self.k + 1) * self.c);
        let taps = self.taps();
        let mut dy = vec![0f32; s.rows() * w];
        let frame = s.j * c;
        dy.par_chunks_mut(s.j * w).enumerate().for_each(|(bt, d)| {
            wide_simd(|| {
                let t = bt % s.t;
                let here = &dout[bt * frame..(bt + 1) * frame];
                for j in 0..s.j {
                    d[j * w..j * w + c].copy_from_slice(&here[j * c..(j + 1) * c]);
                    let d1 = &mut d[j * w + c..j * w + 2 * c];
                    // Θ2's rows of neighbour j: Σ_i A[i, j] dout_i.
                    for i in 0..s.j {
                        let a = self.adj[i * s.j + j];
                        if a != 0.0 {
                            d1.iter_mut().zip(&here[i * c..(i + 1) * c]).for_each(|(d, g)| *d += a * g);
                        }
                    }
                    for &(blk, dt) in &taps {
                        // Frame t's tap output reached frame t - dt.
                        let to = t as isize - dt;
                        if to >= 0 && (to as usize) < s.t {
                            let src = (bt - t + to as usize) * frame + j * c;
                            d[j * w + blk * c..j * w + (blk + 1) * c].copy_from_slice(&dout[src..src + c]);
                        }
                    }
                }
            })
        });
        let mut gcat = vec![0f32; c * w];
        ops::matmul(&mut gcat, u, &dy, c, s.rows(), w, true, false, false);
        let mut du = vec![0f32; s.rows() * c];
        ops::matmul(&mut du, &dy, &self.cat, s.rows(), w, c, false, true, false);
        let centre = (self.k - 1) / 2;
        for i in 0..c {
            let row = &gcat[i * w..(i + 1) * w];
            for o in 0..c {
                self.theta1.gw[i * c + o] += row[o];
                self.gw[(o * c + i) * self.k + centre] += row[o];
                self.theta2.gw[i * c + o] += row[c + o];
            }
            for (slot, tap) in (0..self.k).filter(|&t| t != centre).enumerate() {
                for o in 0..c {
                    self.gw[(o * c + i) * self.k + tap] += row[(2 + slot) * c + o];
                }
            }
        }
        // Each bias reaches every output once (the adjacency's rows sum to 1).
        let mut gb = vec![0f32; c];
        ops::col_sum_acc(&mut gb, dout, c);
        for g in [&mut self.theta1.gb, &mut self.theta2.gb, &mut self.gbias] {
            ops::add_assign(g, &gb);
        }
        du
    }

    fn register(self, grads: &mut GradientsParams, device: &Device) {
        let c = self.c;
        self.theta1.register(grads, device);
        self.theta2.register(grads, device);
        grads.register(self.ids.0, Tensor::<3>::from_data(TensorData::new(self.gw, [c, c, self.k]), device));
        if let Some(id) = self.ids.1 {
            grads.register(id, Tensor::<1>::from_data(TensorData::new(self.gbias, [c]), device));
        }
    }
}

/// `x + Dropout(STConv₂(GELU(STConv₁(GELU(x)))))`.
struct Res {
    c1: Conv,
    c2: Conv,
    p: f64,
}

/// What a residual block's backward reads.
struct ResTape {
    x: Vec<f32>,
    g0: Vec<f32>,
    s1: Vec<f32>,
    g1: Vec<f32>,
    mask: Option<DropMask>,
}

impl Res {
    fn of(r: &ResStConv) -> Self {
        Res { c1: Conv::of(&r.conv1), c2: Conv::of(&r.conv2), p: r.dropout.prob }
    }

    fn forward(&self, x: Vec<f32>, s: Shape, seed: u64) -> (Vec<f32>, ResTape) {
        let g0 = ops::gelu(&x);
        let s1 = self.c1.forward(&g0, s);
        let g1 = ops::gelu(&s1);
        let mut h = self.c2.forward(&g1, s);
        let mask = DropMask::new(self.p, seed);
        if let Some(m) = &mask {
            m.apply(&mut h);
        }
        ops::add_assign(&mut h, &x);
        (h, ResTape { x, g0, s1, g1, mask })
    }

    /// `dx` holds the output's gradient and leaves with the input's.
    fn backward(&mut self, dx: &mut [f32], tape: ResTape, s: Shape) {
        let mut dh = dx.to_vec();
        if let Some(m) = &tape.mask {
            m.apply(&mut dh);
        }
        let mut ds1 = self.c2.backward(&dh, &tape.g1, s);
        ops::gelu_with_backward(&mut ds1, &tape.s1);
        let mut dg0 = self.c1.backward(&ds1, &tape.g0, s);
        ops::gelu_with_backward(&mut dg0, &tape.x);
        ops::add_assign(dx, &dg0);
    }

    fn register(self, grads: &mut GradientsParams, device: &Device) {
        self.c1.register(grads, device);
        self.c2.register(grads, device);
    }
}

/// `y[b, t, o, :] = Σ_i M[o, i] x[b, t, i, :]` (`m: [jo, ji]`); `transpose`
/// applies Mᵀ (the backward).
fn joint_mix(x: &[f32], m: &[f32], jo: usize, ji: usize, c: usize, transpose: bool) -> Vec<f32> {
    let (jin, jout) = if transpose { (jo, ji) } else { (ji, jo) };
    let mut y = vec![0f32; x.len() / jin * jout];
    y.par_chunks_mut(jout * c).zip(x.par_chunks(jin * c)).for_each(|(y, x)| {
        wide_simd(|| {
            for o in 0..jout {
                let yo = &mut y[o * c..(o + 1) * c];
                for i in 0..jin {
                    let a = if transpose { m[i * ji + o] } else { m[o * ji + i] };
                    if a != 0.0 {
                        yo.iter_mut().zip(&x[i * c..(i + 1) * c]).for_each(|(y, v)| *y += a * v);
                    }
                }
            }
        })
    });
    y
}

/// The mean of frame pairs (an odd last frame dropped), and its backward.
fn pool_time(x: &[f32], s: Shape) -> Vec<f32> {
    let (half, f) = (s.t / 2, s.j * s.c);
    let mut y = vec![0f32; s.b * half * f];
    y.par_chunks_mut(f).enumerate().for_each(|(bs, y)| {
        wide_simd(|| {
            let (b, t) = (bs / half, bs % half);
            let a = &x[(b * s.t + 2 * t) * f..][..2 * f];
            y.iter_mut().zip(a[..f].iter().zip(&a[f..])).for_each(|(y, (u, v))| *y = 0.5 * (u + v));
        })
    });
    y
}

fn pool_time_backward(dy: &[f32], s: Shape) -> Vec<f32> {
    let (half, f) = (s.t / 2, s.j * s.c);
    let mut dx = vec![0f32; s.len()];
    dx.par_chunks_mut(f).enumerate().for_each(|(bt, d)| {
        wide_simd(|| {
            let (b, t) = (bt / s.t, bt % s.t);
            if t / 2 < half {
                d.iter_mut().zip(&dy[(b * half + t / 2) * f..][..f]).for_each(|(d, g)| *d = 0.5 * g);
            }
        })
    });
    dx
}

/// Doubles time: frame 2t = ¾ x_t + ¼ x_{t-1}, 2t+1 = ¾ x_t + ¼ x_{t+1}
/// (edges clamped), `vae::pool::upsample_time`; `s` is the input's shape.
fn upsample_time(x: &[f32], s: Shape) -> Vec<f32> {
    let f = s.j * s.c;
    let mut y = vec![0f32; 2 * s.len()];
    y.par_chunks_mut(f).enumerate().for_each(|(bo, y)| {
        wide_simd(|| {
            let (b, o) = (bo / (2 * s.t), bo % (2 * s.t));
            let t = o / 2;
            let other = if o % 2 == 0 { t.saturating_sub(1) } else { (t + 1).min(s.t - 1) };
            let (a, n) = (&x[(b * s.t + t) * f..][..f], &x[(b * s.t + other) * f..][..f]);
            y.iter_mut().zip(a.iter().zip(n)).for_each(|(y, (a, n))| *y = 0.75 * a + 0.25 * n);
        })
    });
    y
}

fn upsample_time_backward(dy: &[f32], s: Shape) -> Vec<f32> {
    let f = s.j * s.c;
    let mut dx = vec![0f32; s.len()];
    dx.par_chunks_mut(s.t * f).zip(dy.par_chunks(2 * s.t * f)).for_each(|(dx, dy)| {
        wide_simd(|| {
            for o in 0..2 * s.t {
                let t = o / 2;
                let other = if o % 2 == 0 { t.saturating_sub(1) } else { (t + 1).min(s.t - 1) };
                let g = &dy[o * f..(o + 1) * f];
                dx[t * f..(t + 1) * f].iter_mut().zip(g).for_each(|(d, g)| *d += 0.75 * g);
                dx[other * f..(other + 1) * f].iter_mut().zip(g).for_each(|(d, g)| *d += 0.25 * g);
            }
        })
    });
    dx
}

/// Rows `[R, J, C]` of joint j as a contiguous `[R, C]`, and back.
fn take_joint(x: &[f32], j: usize, joints: usize, c: usize) -> Vec<f32> {
    x.chunks_exact(joints * c).flat_map(|r| &r[j * c..(j + 1) * c]).copied().collect()
}

fn put_joint(x: &mut [f32], v: &[f32], j: usize, joints: usize, c: usize) {
    x.chunks_exact_mut(joints * c).zip(v.chunks_exact(c)).for_each(|(r, v)| r[j * c..(j + 1) * c].copy_from_slice(v));
}

/// The whole VAE as flat buffers.
struct Net {
    enc: Vec<Mlp2>,
    /// Feature indices of each joint (the encoder's gather).
    feats: Vec<Vec<usize>>,
    down: Vec<(Vec<Res>, Vec<f32>, usize)>,
    part_w: Vec<f32>,
    part_b: Vec<f32>,
    part_gw: Vec<f32>,
    part_gb: Vec<f32>,
    part_ids: (ParamId, ParamId),
    up: Vec<(Vec<f32>, usize, Vec<Res>)>,
    dec: Vec<Mlp2>,
    c: usize,
    parts: usize,
    dim: usize,
}

impl Net {
    fn of(m: &Vae) -> Self {
        let gather: Vec<i64> =
            m.joint_enc.gather.clone().into_data().convert::<i64>().try_into_vec::<i64>().unwrap_or_default();
        let mut feats = Vec::new();
        let mut start = 0;
        for &d in &m.joint_enc.dims {
            feats.push(gather[start..start + d].iter().map(|&i| i as usize).collect());
            start += d;
        }
        let res = |bs: &[ResStConv]| bs.iter().map(Res::of).collect::<Vec<_>>();
        Net {
            enc: m.joint_enc.mlps.iter().map(Mlp2::of).collect(),
            feats,
            down: m
                .down
                .iter()
                .map(|l| (res(&l.blocks), values(l.pool.matrix.clone()), l.pool.matrix.dims()[0]))
                .collect(),
            part_w: values(m.dist.weight.val()),
            part_b: values(m.dist.bias.val()),
            part_gw: vec![0.0; m.dist.weight.val().dims().iter().product()],
            part_gb: vec![0.0; m.dist.bias.val().dims().iter().product()],
            part_ids: (m.dist.weight.id, m.dist.bias.id),
            up: m
                .up
                .iter()
                .map(|l| (values(l.unpool.matrix.clone()), l.unpool.matrix.dims()[0], res(&l.blocks)))
                .collect(),
            dec: m.joint_dec.mlps.iter().map(Mlp2::of).collect(),
            c: m.config.latent_dim,
            parts: m.body_parts(),
            dim: m.feature_dim(),
        }
    }

    fn step(&mut self, bt: &VaeBatch, w: &LossWeights, joints: usize) -> LossValues {
        let (b, n, c, d) = (bt.batch, bt.frames, self.c, self.dim);
        let rows = b * n;
        let nj = self.enc.len();
        // Joint encoder: [B·N, D] -> [B, N, J, C].
        let mut h = vec![0f32; rows * nj * c];
        let mut enc_tapes = Vec::with_capacity(nj);
        for (j, mlp) in self.enc.iter().enumerate() {
            let idx = &self.feats[j];
            let xj: Vec<f32> = bt.x.chunks_exact(d).flat_map(|r| idx.iter().map(move |&i| r[i])).collect();
            let (y, tape) = mlp.forward(xj);
            put_joint(&mut h, &y, j, nj, c);
            enc_tapes.push(tape);
        }
        let mut s = Shape { b, t: n, j: nj, c };
        let mut seed = bt.dropout_seed;
        let mut next_seed = || {
            seed = seed.wrapping_add(0x9E37_79B9_7F4A_7C15);
            seed
        };
        let mut down_tapes = Vec::new();
        for (blocks, pool, jc) in &self.down {
            let mut tapes = Vec::new();
            for r in blocks {
                let (y, tape) = r.forward(h, s, next_seed());
                h = y;
                tapes.push(tape);
            }
            let mixed = joint_mix(&h, pool, *jc, s.j, c, false);
            let ms = Shape { j: *jc, ..s };
            h = pool_time(&mixed, ms);
            down_tapes.push((tapes, s));
            s = Shape { t: s.t / 2, ..ms };
        }
        // Posterior: per part, [B·T, C] -> [B·T, 2C] = (μ, log σ²).
        let (p, tl) = (self.parts, s.t);
        let lat = b * tl * p * c;
        let (mut mu, mut lv) = (vec![0f32; lat], vec![0f32; lat]);
        let mut hp_all = Vec::with_capacity(p);
        for part in 0..p {
            let hp = take_joint(&h, part, p, c);
            let st = ops::linear(
                &hp,
                &self.part_w[part * c * 2 * c..][..c * 2 * c],
                &self.part_b[part * 2 * c..][..2 * c],
                b * tl,
                c,
                2 * c,
            );
            for (r, v) in st.chunks_exact(2 * c).enumerate() {
                mu[(r * p + part) * c..][..c].copy_from_slice(&v[..c]);
                lv[(r * p + part) * c..][..c].copy_from_slice(&v[c..]);
            }
            hp_all.push(hp);
        }
        let sd: Vec<f32> = lv.iter().map(|v| (0.5 * v).exp()).collect();
        let mut z: Vec<f32> = mu.iter().zip(bt.eps).zip(&sd).map(|((m, e), s)| m + e * s).collect();
        let mut up_tapes = Vec::new();
        for (unpool, jf, blocks) in &self.up {
            let mixed = joint_mix(&z, unpool, *jf, s.j, c, false);
            let ms = Shape { j: *jf, ..s };
            let mut x = upsample_time(&mixed, ms);
            let bs = Shape { t: 2 * s.t, ..ms };
            let mut tapes = Vec::new();
            for r in blocks {
                let (y, tape) = r.forward(x, bs, next_seed());
                x = y;
                tapes.push(tape);
            }
            up_tapes.push((s, tapes));
            z = x;
            s = bs;
        }
        let top = z;
        // Joint decoder: [B, N, J, C] -> [B·N, D].
        let mut recon = vec![0f32; rows * d];
        let mut dec_tapes = Vec::with_capacity(nj);
        for (j, mlp) in self.dec.iter().enumerate() {
            let (y, tape) = mlp.forward(take_joint(&top, j, nj, c));
            let idx = &self.feats[j];
            recon.chunks_exact_mut(d).zip(y.chunks_exact(idx.len())).for_each(|(r, y)| {
                idx.iter().zip(y).for_each(|(&i, &v)| r[i] = v);
            });
            dec_tapes.push(tape);
        }

        // The loss and its gradient with respect to the reconstruction.
        let layout = Layout::new(joints);
        let (ric, vel) = (layout.ric(), layout.vel());
        let (mut sum_all, mut sum_ric, mut sum_vel) = (0f64, 0f64, 0f64);
        let mut drec = vec![0f32; rows * d];
        let n_all = (rows * d) as f32;
        let (n_ric, n_vel) = ((rows * ric.len()) as f32, (rows * vel.len()) as f32);
        for (i, (r, x)) in recon.iter().zip(bt.x).enumerate() {
            let f = i % d;
            let diff = r - x;
            let a = diff.abs();
            let q = a.min(1.0);
            let l = (q * (a - 0.5 * q)) as f64;
            let gsl = diff.clamp(-1.0, 1.0);
            sum_all += l;
            let mut g = gsl / n_all;
            if ric.contains(&f) {
                sum_ric += l;
                g += w.pos * gsl / n_ric;
            }
            if vel.contains(&f) {
                sum_vel += l;
                g += w.vel * gsl / n_vel;
            }
            drec[i] = g;
        }
        // Heading: Smooth-L1 of the running sums of feature 0 over time.
        let mut sum_head = 0f64;
        for bi in 0..b {
            let (mut cp, mut cx) = (0f32, 0f32);
            let mut gcum = vec![0f32; n];
            for (t, g) in gcum.iter_mut().enumerate() {
                cp += recon[(bi * n + t) * d];
                cx += bt.x[(bi * n + t) * d];
                let diff = cp - cx;
                let q = diff.abs().min(1.0);
                sum_head += (q * (diff.abs() - 0.5 * q)) as f64;
                *g = w.heading * diff.clamp(-1.0, 1.0) / rows as f32;
            }
            let mut acc = 0f32;
            for t in (0..n).rev() {
                acc += gcum[t];
                drec[(bi * n + t) * d] += acc;
            }
        }
        let m_lat = lat as f32;
        let kl: f64 =
            mu.iter().zip(&lv).map(|(m, l)| 0.5 * (m * m + l.exp() - l - 1.0) as f64).sum::<f64>() / lat as f64;
        let v = LossValues {
            recon: (sum_all / n_all as f64) as f32,
            pos: (sum_ric / n_ric as f64) as f32,
            vel: (sum_vel / n_vel as f64) as f32,
            kl: kl as f32,
            heading: (sum_head / rows as f64) as f32,
            total: 0.0,
        };
        let values =
            LossValues { total: v.recon + w.pos * v.pos + w.vel * v.vel + w.kl * v.kl + w.heading * v.heading, ..v };

        // Backward: the decoder.
        let mut dtop = vec![0f32; rows * nj * c];
        for (j, (mlp, tape)) in self.dec.iter_mut().zip(&dec_tapes).enumerate().rev() {
            let idx = &self.feats[j];
            let dy: Vec<f32> = drec.chunks_exact(d).flat_map(|r| idx.iter().map(move |&i| r[i])).collect();
            let dh = mlp.backward(&dy, tape, true).expect("asked for dx");
            put_joint(&mut dtop, &dh, j, nj, c);
        }
        let mut dz = dtop;
        for ((unpool, jf, blocks), (s_in, tapes)) in self.up.iter_mut().zip(up_tapes).rev() {
            let bs = Shape { t: 2 * s_in.t, j: *jf, ..s_in };
            for (r, tape) in blocks.iter_mut().zip(tapes).rev() {
                r.backward(&mut dz, tape, bs);
            }
            let ms = Shape { j: *jf, ..s_in };
            let dmixed = upsample_time_backward(&dz, ms);
            dz = joint_mix(&dmixed, unpool, *jf, s_in.j, c, true);
        }
        // Reparameterisation and KL.
        let kl_scale = w.kl / m_lat;
        let mut dstats = vec![0f32; b * tl * p * 2 * c];
        for i in 0..lat {
            let (r, pc) = (i / (p * c), i % (p * c));
            let (part, ch) = (pc / c, pc % c);
            let dmu = dz[i] + kl_scale * mu[i];
            let dlv = dz[i] * bt.eps[i] * 0.5 * sd[i] + kl_scale * 0.5 * (lv[i].exp() - 1.0);
            let base = (part * b * tl + r) * 2 * c;
            dstats[base + ch] = dmu;
            dstats[base + c + ch] = dlv;
        }
        let mut dh = vec![0f32; b * tl * p * c];
        for (part, hp) in hp_all.iter().enumerate() {
            let ds = &dstats[part * b * tl * 2 * c..][..b * tl * 2 * c];
            let (gw, gb) =
                (&mut self.part_gw[part * c * 2 * c..][..c * 2 * c], &mut self.part_gb[part * 2 * c..][..2 * c]);
            let dx = ops::linear_backward(
                ds,
                hp,
                &self.part_w[part * c * 2 * c..][..c * 2 * c],
                b * tl,
                c,
                2 * c,
                gw,
                gb,
                true,
            )
            .expect("asked for dx");
            put_joint(&mut dh, &dx, part, p, c);
        }
        // The encoder.
        for ((blocks, pool, jc), (tapes, s_in)) in self.down.iter_mut().zip(down_tapes).rev() {
            let ms = Shape { j: *jc, ..s_in };
            let dmixed = pool_time_backward(&dh, ms);
            dh = joint_mix(&dmixed, pool, *jc, s_in.j, c, true);
            for (r, tape) in blocks.iter_mut().zip(tapes).rev() {
                r.backward(&mut dh, tape, s_in);
            }
        }
        for (j, (mlp, tape)) in self.enc.iter_mut().zip(&enc_tapes).enumerate() {
            mlp.backward(&take_joint(&dh, j, nj, c), tape, false);
        }
        values
    }

    fn register(self, grads: &mut GradientsParams, device: &Device) {
        for m in self.enc.into_iter().chain(self.dec) {
            m.fc1.register(grads, device);
            m.fc2.register(grads, device);
        }
        for (blocks, _, _) in self.down {
            blocks.into_iter().for_each(|r| r.register(grads, device));
        }
        for (_, _, blocks) in self.up {
            blocks.into_iter().for_each(|r| r.register(grads, device));
        }
        let (p, c) = (self.parts, self.c);
        grads.register(self.part_ids.0, Tensor::<3>::from_data(TensorData::new(self.part_gw, [p, c, 2 * c]), device));
        grads.register(self.part_ids.1, Tensor::<2>::from_data(TensorData::new(self.part_gb, [p, 2 * c]), device));
    }
}
