//! CPU kernels with their backward passes, on row-major `f32` slices.
//!
//! Matrix products go to the `gemm` crate (burn-flex's own kernel) with
//! strides instead of transposed copies; the element-wise ops run over
//! blocks of rows on every core, compiled for AVX2 where the CPU has it.

use crate::nn::{erf, exp, wide_simd};
use gemm::{gemm, Parallelism};
use rayon::prelude::*;

/// Rows per parallel block of the element-wise kernels.
const BLOCK: usize = 64;

/// `c[m, n] (+)= A[m, k] · B[k, n]`; `ta`: A is stored as [k, m], `tb`: B
/// as [n, k]; `acc` adds to `c` instead of overwriting it.
#[allow(clippy::too_many_arguments)] // a GEMM's own arguments
pub fn matmul(c: &mut [f32], a: &[f32], b: &[f32], m: usize, k: usize, n: usize, ta: bool, tb: bool, acc: bool) {
    assert!(c.len() >= m * n && a.len() >= m * k && b.len() >= k * n, "matmul operand sizes");
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !acc {
            c[..m * n].fill(0.0);
        }
        return;
    }
    // A small weight gradient (m·n, long k) splits k over the cores: gemm splits only m and n.
    let threads = rayon::current_num_threads();
    if ta && !tb && threads > 1 && m * n <= 128 * 128 && k >= 1024 {
        let chunk = k.div_ceil(threads);
        let parts: Vec<Vec<f32>> = (0..k.div_ceil(chunk))
            .into_par_iter()
            .map(|p| {
                let (k0, k1) = (p * chunk, ((p + 1) * chunk).min(k));
                let mut part = vec![0f32; m * n];
                raw(&mut part, &a[k0 * m..k1 * m], &b[k0 * n..k1 * n], m, k1 - k0, n, true, false, false, false);
                part
            })
            .collect();
        if !acc {
            c[..m * n].fill(0.0);
        }
        for part in parts {
            c[..m * n].iter_mut().zip(part).for_each(|(c, p)| *c += p);
        }
        return;
    }
    raw(c, a, b, m, k, n, ta, tb, acc, m * n * k >= 1 << 18);
}

#[allow(clippy::too_many_arguments)]
fn raw(c: &mut [f32], a: &[f32], b: &[f32], m: usize, k: usize, n: usize, ta: bool, tb: bool, acc: bool, par: bool) {
    let (a_rs, a_cs) = if ta { (1, m as isize) } else { (k as isize, 1) };
    let (b_rs, b_cs) = if tb { (1, k as isize) } else { (n as isize, 1) };
    let par = if par { Parallelism::Rayon(0) } else { Parallelism::None };
    // SAFETY: the sizes were checked against m, k, n; the strides stay inside them.
    unsafe {
        gemm(
            m,
            n,
            k,
            c.as_mut_ptr(),
            1,
            n as isize,
            acc,
            a.as_ptr(),
            a_cs,
            a_rs,
            b.as_ptr(),
            b_cs,
            b_rs,
            1.0,
            1.0,
            false,
            false,
            false,
            par,
        )
    }
}

/// `y[rows, o] = x[rows, i] · w[i, o] + bias`.
pub fn linear(x: &[f32], w: &[f32], bias: &[f32], rows: usize, i: usize, o: usize) -> Vec<f32> {
    let mut y = vec![0f32; rows * o];
    par_rows(&mut y, o, |_, block| block.chunks_exact_mut(o).for_each(|r| r.copy_from_slice(bias)));
    matmul(&mut y, x, w, rows, i, o, false, false, true);
    y
}

/// The backward of [`linear`]: adds `xᵀ·dy` to `gw` and the column sums of
/// `dy` to `gb`; returns `dy · wᵀ` when `dx` is wanted.
#[allow(clippy::too_many_arguments)]
pub fn linear_backward(
    dy: &[f32],
    x: &[f32],
    w: &[f32],
    rows: usize,
    i: usize,
    o: usize,
    gw: &mut [f32],
    gb: &mut [f32],
    want_dx: bool,
) -> Option<Vec<f32>> {
    matmul(gw, x, dy, i, rows, o, true, false, true);
    col_sum_acc(gb, dy, o);
    want_dx.then(|| {
        let mut dx = vec![0f32; rows * i];
        matmul(&mut dx, dy, w, rows, o, i, false, true, false);
        dx
    })
}

/// `g[w] += Σ_rows x[r, w]`.
pub fn col_sum_acc(g: &mut [f32], x: &[f32], width: usize) {
    let sums = x
        .par_chunks(BLOCK * width)
        .map(|block| {
            wide_simd(|| {
                let mut s = vec![0f32; width];
                block.chunks_exact(width).for_each(|r| s.iter_mut().zip(r).for_each(|(s, v)| *s += v));
                s
            })
        })
        .collect::<Vec<_>>();
    // Block by block in order: a reduction tree that follows work stealing would change the bits.
    for s in sums {
        g.iter_mut().zip(s).for_each(|(g, s)| *g += s);
    }
}

/// Applies `f` to blocks of whole rows of `x` in parallel, with the block's first row index.
pub fn par_rows(x: &mut [f32], width: usize, f: impl Fn(usize, &mut [f32]) + Sync) {
    x.par_chunks_mut(BLOCK * width).enumerate().for_each(|(b, block)| wide_simd(|| f(b * BLOCK, block)));
}

/// Σ f(x) over eight lanes (a float sum in one chain does not vectorise).
#[inline(always)]
fn sum8(x: &[f32], f: impl Fn(f32) -> f32) -> f32 {
    let mut acc = [0f32; 8];
    let chunks = x.chunks_exact(8);
    let tail: f32 = chunks.remainder().iter().map(|&v| f(v)).sum();
    for c in chunks {
        for l in 0..8 {
            acc[l] += f(c[l]);
        }
    }
    acc.iter().sum::<f32>() + tail
}

/// LayerNorm over rows of `d` (ε = 1e-5): returns y and keeps x̂ and 1/σ per row.
pub fn layer_norm(x: &[f32], gamma: &[f32], beta: &[f32], d: usize) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let rows = x.len() / d;
    let (mut y, mut xhat, mut rstd) = (vec![0f32; x.len()], vec![0f32; x.len()], vec![0f32; rows]);
    y.par_chunks_mut(BLOCK * d)
        .zip(xhat.par_chunks_mut(BLOCK * d))
        .zip(rstd.par_chunks_mut(BLOCK))
        .zip(x.par_chunks(BLOCK * d))
        .for_each(|(((y, xh), rs), x)| {
            wide_simd(|| {
                for (((y, xh), rs), x) in
                    y.chunks_exact_mut(d).zip(xh.chunks_exact_mut(d)).zip(rs).zip(x.chunks_exact(d))
                {
                    let mean = sum8(x, |v| v) / d as f32;
                    let var = sum8(x, |v| (v - mean) * (v - mean)) / d as f32;
                    *rs = 1.0 / (var + 1e-5).sqrt();
                    for (((y, xh), x), (g, b)) in y.iter_mut().zip(xh.iter_mut()).zip(x).zip(gamma.iter().zip(beta)) {
                        *xh = (x - mean) * *rs;
                        *y = *xh * g + b;
                    }
                }
            })
        });
    (y, xhat, rstd)
}

/// The backward of [`layer_norm`]: adds dx to `dx`, dγ to `gg`, dβ to `gb`.
#[allow(clippy::too_many_arguments)] // the saved forward, the parameters and three gradients
pub fn layer_norm_backward(
    dy: &[f32],
    xhat: &[f32],
    rstd: &[f32],
    gamma: &[f32],
    d: usize,
    dx: &mut [f32],
    gg: &mut [f32],
    gb: &mut [f32],
) {
    let sums = dx
        .par_chunks_mut(BLOCK * d)
        .zip(dy.par_chunks(BLOCK * d))
        .zip(xhat.par_chunks(BLOCK * d))
        .zip(rstd.par_chunks(BLOCK))
        .map(|(((dx, dy), xh), rs)| {
            wide_simd(|| {
                let (mut sg, mut sb) = (vec![0f32; d], vec![0f32; d]);
                let mut dxh = vec![0f32; d];
                for (((dx, dy), xh), rs) in
                    dx.chunks_exact_mut(d).zip(dy.chunks_exact(d)).zip(xh.chunks_exact(d)).zip(rs)
                {
                    let (mut m1, mut m2) = (0f32, 0f32);
                    for j in 0..d {
                        sg[j] += dy[j] * xh[j];
                        sb[j] += dy[j];
                        dxh[j] = dy[j] * gamma[j];
                        m1 += dxh[j];
                        m2 += dxh[j] * xh[j];
                    }
                    let (m1, m2) = (m1 / d as f32, m2 / d as f32);
                    for j in 0..d {
                        dx[j] += rs * (dxh[j] - m1 - xh[j] * m2);
                    }
                }
                (sg, sb)
            })
        })
        .collect::<Vec<_>>();
    for (sg, sb) in sums {
        gg.iter_mut().zip(sg).for_each(|(g, s)| *g += s);
        gb.iter_mut().zip(sb).for_each(|(g, s)| *g += s);
    }
}

/// Exact GELU of every value of `x`.
pub fn gelu(x: &[f32]) -> Vec<f32> {
    let mut y = vec![0f32; x.len()];
    y.par_chunks_mut(BLOCK * 64).zip(x.par_chunks(BLOCK * 64)).for_each(|(y, x)| {
        wide_simd(|| {
            y.iter_mut().zip(x).for_each(|(y, &x)| *y = 0.5 * x * (1.0 + erf(x * std::f32::consts::FRAC_1_SQRT_2)))
        })
    });
    y
}

/// GELU(x) and `dy · GELU'(x)` in place of `dy` (Φ(x) + x φ(x)), one erf per value.
pub fn gelu_with_backward(dy: &mut [f32], x: &[f32]) -> Vec<f32> {
    const INV_SQRT_2PI: f32 = 0.398_942_3;
    let mut y = vec![0f32; x.len()];
    y.par_chunks_mut(BLOCK * 64).zip(dy.par_chunks_mut(BLOCK * 64)).zip(x.par_chunks(BLOCK * 64)).for_each(
        |((y, dy), x)| {
            wide_simd(|| {
                for ((y, g), &x) in y.iter_mut().zip(dy.iter_mut()).zip(x) {
                    let cdf = 0.5 * (1.0 + erf(x * std::f32::consts::FRAC_1_SQRT_2));
                    *y = x * cdf;
                    *g *= cdf + x * INV_SQRT_2PI * exp(-0.5 * x * x);
                }
            })
        },
    );
    y
}

/// SiLU x·σ(x) of a small tensor (the timestep embedding).
pub fn silu(x: &[f32]) -> Vec<f32> {
    x.iter().map(|&v| v / (1.0 + (-v).exp())).collect()
}

/// `dy · SiLU'(x)`.
pub fn silu_backward(dy: &[f32], x: &[f32]) -> Vec<f32> {
    dy.iter()
        .zip(x)
        .map(|(g, &v)| {
            let s = 1.0 / (1.0 + (-v).exp());
            g * s * (1.0 + v * (1.0 - s))
        })
        .collect()
}

/// ReLU in place.
pub fn relu(x: &mut [f32]) {
    par_rows(x, 1, |_, v| v.iter_mut().for_each(|v| *v = v.max(0.0)));
}

/// Zeroes `dy` where the ReLU's output `y` is 0.
pub fn relu_backward(dy: &mut [f32], y: &[f32]) {
    dy.par_chunks_mut(BLOCK * 64).zip(y.par_chunks(BLOCK * 64)).for_each(|(dy, y)| {
        dy.iter_mut().zip(y).for_each(|(g, y)| {
            if *y <= 0.0 {
                *g = 0.0
            }
        })
    });
}

/// Inverted dropout with a mask that is a pure function of (seed, index),
/// so the backward recomputes it instead of storing it.
#[derive(Clone, Copy, Debug)]
pub struct DropMask {
    pub seed: u64,
    /// Values are kept where the hash is at or above this.
    threshold: u32,
    scale: f32,
}

impl DropMask {
    /// `None` when `p` is 0 (nothing dropped).
    pub fn new(p: f64, seed: u64) -> Option<Self> {
        (p > 0.0).then(|| DropMask { seed, threshold: (p * 4_294_967_296.0) as u32, scale: (1.0 / (1.0 - p)) as f32 })
    }

    /// 0 or 1/(1−p) for value `i`.
    #[inline(always)]
    pub fn factor(&self, i: usize) -> f32 {
        let mut z = self.seed.wrapping_add((i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        if ((z ^ (z >> 31)) >> 32) as u32 >= self.threshold {
            self.scale
        } else {
            0.0
        }
    }

    /// Multiplies every value by its factor (the forward and the backward alike).
    pub fn apply(&self, x: &mut [f32]) {
        let width = 64;
        par_rows(x, width, |row, v| {
            let base = row * width;
            v.iter_mut().enumerate().for_each(|(i, v)| *v *= self.factor(base + i));
        });
    }
}

/// The residual update `x += h · (1 + scale_b) + shift_b`, with `ss` [B, 2D]
/// = [scale | shift] and `per` rows of `x` per batch row.
pub fn film_residual(x: &mut [f32], h: &[f32], ss: &[f32], d: usize, per: usize) {
    x.par_chunks_mut(per * d).zip(h.par_chunks(per * d)).zip(ss.par_chunks(2 * d)).for_each(|((x, h), ss)| {
        let (scale, shift) = ss.split_at(d);
        wide_simd(|| {
            x.chunks_exact_mut(d).zip(h.chunks_exact(d)).for_each(|(r, h)| {
                for j in 0..d {
                    r[j] += h[j] * (1.0 + scale[j]) + shift[j];
                }
            })
        })
    });
}

/// The backward of [`film_residual`] for input `h`: returns dh and d[scale | shift] [B, 2D].
pub fn film_backward(dy: &[f32], h: &[f32], ss: &[f32], d: usize, per: usize) -> (Vec<f32>, Vec<f32>) {
    let mut dh = vec![0f32; dy.len()];
    let mut dss = vec![0f32; ss.len()];
    dh.par_chunks_mut(per * d)
        .zip(dss.par_chunks_mut(2 * d))
        .zip(dy.par_chunks(per * d).zip(h.par_chunks(per * d)))
        .zip(ss.par_chunks(2 * d))
        .for_each(|(((dh, dss), (dy, h)), ss)| {
            let scale = &ss[..d];
            let (dscale, dshift) = dss.split_at_mut(d);
            wide_simd(|| {
                for ((dh, dy), h) in dh.chunks_exact_mut(d).zip(dy.chunks_exact(d)).zip(h.chunks_exact(d)) {
                    for j in 0..d {
                        dh[j] = dy[j] * (1.0 + scale[j]);
                        dscale[j] += dy[j] * h[j];
                        dshift[j] += dy[j];
                    }
                }
            })
        });
    (dh, dss)
}

/// Adds `b` into `a`.
pub fn add_assign(a: &mut [f32], b: &[f32]) {
    a.par_chunks_mut(BLOCK * 64).zip(b.par_chunks(BLOCK * 64)).for_each(|(a, b)| {
        wide_simd(|| a.iter_mut().zip(b).for_each(|(a, b)| *a += b));
    });
}
