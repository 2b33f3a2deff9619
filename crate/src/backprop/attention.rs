//! Scaled dot-product attention over groups of token rows, forward and
//! backward, without copies: a group's queries and keys are arithmetic
//! progressions of rows of the token-major [N, D] buffers (one body part's
//! frames, one frame's parts, one motion's tokens), and a head is a range
//! of columns. Padded keys are left out rather than masked, which gives the
//! same weights as a −10⁹ mask (exp underflows to exactly 0).

use super::ops::DropMask;
use crate::nn::{exp, wide_simd};
use rayon::prelude::*;

/// Rows `start, start + stride, …` (`len` of them).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Rows {
    pub start: usize,
    pub stride: usize,
    pub len: usize,
}

impl Rows {
    #[inline(always)]
    fn at(&self, i: usize) -> usize {
        self.start + i * self.stride
    }
}

/// One attention's groups: the query rows and key rows of each.
pub struct Groups {
    pub queries: Vec<Rows>,
    pub keys: Vec<Rows>,
    /// Offset of each group's probabilities in the saved buffer.
    offsets: Vec<usize>,
    total: usize,
    max_queries: usize,
    max_keys: usize,
}

impl Groups {
    pub fn new(queries: Vec<Rows>, keys: Vec<Rows>, heads: usize) -> Self {
        assert_eq!(queries.len(), keys.len(), "one key range per query range");
        let mut offsets = Vec::with_capacity(queries.len());
        let mut total = 0;
        for (q, k) in queries.iter().zip(&keys) {
            offsets.push(total);
            total += heads * q.len * k.len;
        }
        let longest = |rows: &[Rows]| rows.iter().map(|r| r.len).max().unwrap_or(0);
        let (max_queries, max_keys) = (longest(&queries), longest(&keys));
        Groups { queries, keys, offsets, total, max_queries, max_keys }
    }

    /// Floats of one task's scratch: a head's transposed keys (`hd` × keys)
    /// or its dropped weights (queries × keys).
    fn scratch(&self, hd: usize) -> usize {
        self.max_keys * hd.max(self.max_queries)
    }
}

/// Saved by the forward for the backward: the softmax weights before dropout.
pub struct AttentionTape {
    probs: Vec<f32>,
    drop: Option<DropMask>,
}

/// A pointer that parallel tasks write through at disjoint rows.
#[derive(Clone, Copy)]
struct Shared(*mut f32);
// SAFETY: every task writes only the rows of its own group; groups never share rows.
unsafe impl Send for Shared {}
unsafe impl Sync for Shared {}

impl Shared {
    /// # Safety
    /// `at..at + len` lies in the buffer and no other task touches it meanwhile.
    #[inline(always)]
    unsafe fn slice<'a>(self, at: usize, len: usize) -> &'a mut [f32] {
        unsafe { std::slice::from_raw_parts_mut(self.0.add(at), len) }
    }
}

#[inline(always)]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0f32; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let tail: f32 = ca.remainder().iter().zip(cb.remainder()).map(|(x, y)| x * y).sum();
    for (x, y) in ca.zip(cb) {
        for l in 0..8 {
            acc[l] += x[l] * y[l];
        }
    }
    acc.iter().sum::<f32>() + tail
}

/// Keys at or above this count go through a transposed copy (one
/// vectorised multiply-add per channel over all keys); fewer keys (the
/// skeletal attention's 7) through one dot product each.
const TRANSPOSE_FROM: usize = 16;

#[inline(always)]
fn axpy(y: &mut [f32], a: f32, x: &[f32]) {
    y.iter_mut().zip(x).for_each(|(y, x)| *y += a * x);
}

/// `kt[c·lk + j] = x[row_j, cols.start + c]`: a head's keys (or values) as
/// columns, so a query's scores are `hd` contiguous multiply-adds over the
/// keys (vectorised) instead of `lk` dot products with horizontal sums.
#[inline(always)]
fn transpose_head(kt: &mut [f32], x: &[f32], rows: Rows, d: usize, col: usize, hd: usize) {
    for j in 0..rows.len {
        let r = &x[rows.at(j) * d + col..][..hd];
        for (c, v) in r.iter().enumerate() {
            kt[c * rows.len + j] = *v;
        }
    }
}

/// `s[j] = q · x[row_j]` for the head's columns: from the transposed copy
/// `kt` when there is one.
#[inline(always)]
fn scores(s: &mut [f32], q: &[f32], kt: &[f32], x: &[f32], rows: Rows, d: usize, col: usize) {
    let lk = s.len();
    if lk >= TRANSPOSE_FROM {
        s.fill(0.0);
        for (c, &qc) in q.iter().enumerate() {
            axpy(s, qc, &kt[c * lk..(c + 1) * lk]);
        }
    } else {
        for (j, s) in s.iter_mut().enumerate() {
            *s = dot(q, &x[rows.at(j) * d + col..][..q.len()]);
        }
    }
}

/// Groups with at least this many queries and keys run as five small
/// strided GEMMs a head (`gemm` on one core, the cores taking groups);
/// smaller ones (the skeletal attention's 7 × 7) as the loops below.
const GEMM_FROM: (usize, usize) = (16, 8);

/// `dst[m, n] = scale · A[m, k] · B[k, n]`, every operand by (row, column) strides.
///
/// # Safety
/// Every index the strides reach lies in its buffer, and no other task writes `dst`'s part.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
unsafe fn gemm_strided(
    (m, n, k): (usize, usize, usize),
    dst: *mut f32,
    dst_rs: usize,
    a: *const f32,
    (a_rs, a_cs): (usize, usize),
    b: *const f32,
    (b_rs, b_cs): (usize, usize),
    scale: f32,
) {
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst,
            1,
            dst_rs as isize,
            false,
            a,
            a_cs as isize,
            a_rs as isize,
            b,
            b_cs as isize,
            b_rs as isize,
            0.0,
            scale,
            false,
            false,
            false,
            gemm::Parallelism::None,
        )
    }
}

/// Row-wise softmax of `s` [lq, lk] in place (the scores come scaled from the GEMM).
#[inline(always)]
fn softmax_rows(s: &mut [f32], lk: usize) {
    for row in s.chunks_exact_mut(lk) {
        let max = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        row.iter_mut().for_each(|x| *x = exp(*x - max));
        let inv = 1.0 / row.iter().sum::<f32>();
        row.iter_mut().for_each(|x| *x *= inv);
    }
}

/// The dropped weights P' = P · mask of one head, from P at `at` in the saved buffer.
#[inline(always)]
fn dropped(out: &mut [f32], p: &[f32], drop: Option<DropMask>, at: usize) {
    match drop {
        Some(m) => out.iter_mut().zip(p).enumerate().for_each(|(i, (o, p))| *o = p * m.factor(at + i)),
        None => out.copy_from_slice(p),
    }
}

/// softmax(Q Kᵀ/√d) V per group and head, with dropout on the weights.
/// `q` holds the query rows, `k` and `v` the key rows, all `d` wide; the
/// output has `q`'s rows.
pub fn forward(
    q: &[f32],
    k: &[f32],
    v: &[f32],
    d: usize,
    heads: usize,
    groups: &Groups,
    drop: Option<DropMask>,
) -> (Vec<f32>, AttentionTape) {
    let hd = d / heads;
    let scale = 1.0 / (hd as f32).sqrt();
    let mut out = vec![0f32; q.len()];
    let mut probs = vec![0f32; groups.total];
    let (o_ptr, p_ptr) = (Shared(out.as_mut_ptr()), Shared(probs.as_mut_ptr()));
    (0..groups.queries.len()).into_par_iter().for_each_init(
        || vec![0f32; groups.scratch(hd)],
        |kt, g| {
            let (qr, kr, off) = (groups.queries[g], groups.keys[g], groups.offsets[g]);
            if qr.len >= GEMM_FROM.0 && kr.len >= GEMM_FROM.1 {
                let (lq, lk) = (qr.len, kr.len);
                let pd = &mut kt[..lq * lk];
                return wide_simd(|| {
                    for h in 0..heads {
                        let at = off + h * lq * lk;
                        // SAFETY: group g's probabilities, output rows and scratch are its own;
                        // the strides stay inside its query and key rows.
                        unsafe {
                            let p = p_ptr.slice(at, lq * lk);
                            let (qh, kh) =
                                (q.as_ptr().add(qr.start * d + h * hd), k.as_ptr().add(kr.start * d + h * hd));
                            gemm_strided(
                                (lq, lk, hd),
                                p.as_mut_ptr(),
                                lk,
                                qh,
                                (qr.stride * d, 1),
                                kh,
                                (1, kr.stride * d),
                                scale,
                            );
                            softmax_rows(p, lk);
                            dropped(pd, p, drop, at);
                            let vh = v.as_ptr().add(kr.start * d + h * hd);
                            let oh = o_ptr.0.add(qr.start * d + h * hd);
                            gemm_strided(
                                (lq, hd, lk),
                                oh,
                                qr.stride * d,
                                pd.as_ptr(),
                                (lk, 1),
                                vh,
                                (kr.stride * d, 1),
                                1.0,
                            );
                        }
                    }
                });
            }
            let kt = &mut kt[..hd * kr.len];
            wide_simd(|| {
                for h in 0..heads {
                    if kr.len >= TRANSPOSE_FROM {
                        transpose_head(kt, k, kr, d, h * hd, hd);
                    }
                    for i in 0..qr.len {
                        let qi = &q[qr.at(i) * d + h * hd..][..hd];
                        let at = off + (h * qr.len + i) * kr.len;
                        // SAFETY: group g's probabilities and output rows are its own.
                        let p = unsafe { p_ptr.slice(at, kr.len) };
                        scores(p, qi, kt, k, kr, d, h * hd);
                        let max = p.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                        p.iter_mut().for_each(|x| *x = exp((*x - max) * scale));
                        let inv = 1.0 / p.iter().sum::<f32>();
                        p.iter_mut().for_each(|x| *x *= inv);
                        let o = unsafe { o_ptr.slice(qr.at(i) * d + h * hd, hd) };
                        for (j, &pj) in p.iter().enumerate() {
                            let w = drop.map_or(pj, |m| pj * m.factor(at + j));
                            axpy(o, w, &v[kr.at(j) * d + h * hd..][..hd]);
                        }
                    }
                }
            })
        },
    );
    (out, AttentionTape { probs, drop })
}

/// The backward of [`forward`]: dQ (query rows), dK and dV (key rows).
#[allow(clippy::too_many_arguments)]
pub fn backward(
    dout: &[f32],
    q: &[f32],
    k: &[f32],
    v: &[f32],
    d: usize,
    heads: usize,
    groups: &Groups,
    tape: &AttentionTape,
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let hd = d / heads;
    let scale = 1.0 / (hd as f32).sqrt();
    let (mut dq, mut dk, mut dv) = (vec![0f32; q.len()], vec![0f32; k.len()], vec![0f32; v.len()]);
    let (dq_ptr, dk_ptr, dv_ptr) = (Shared(dq.as_mut_ptr()), Shared(dk.as_mut_ptr()), Shared(dv.as_mut_ptr()));
    (0..groups.queries.len()).into_par_iter().for_each_init(
        || (vec![0f32; groups.scratch(hd)], vec![0f32; groups.max_queries.max(1) * groups.max_keys]),
        |(vt, ds), g| {
            let (qr, kr, off) = (groups.queries[g], groups.keys[g], groups.offsets[g]);
            if qr.len >= GEMM_FROM.0 && kr.len >= GEMM_FROM.1 {
                let (lq, lk) = (qr.len, kr.len);
                let (pd, ds) = (&mut vt[..lq * lk], &mut ds[..lq * lk]);
                return wide_simd(|| {
                    for h in 0..heads {
                        let at = off + h * lq * lk;
                        let p = &tape.probs[at..at + lq * lk];
                        let col = h * hd;
                        let (q_rs, k_rs) = (qr.stride * d, kr.stride * d);
                        // SAFETY: as in the forward; dQ rows and dK, dV rows are group g's own.
                        unsafe {
                            let vh = v.as_ptr().add(kr.start * d + col);
                            let doh = dout.as_ptr().add(qr.start * d + col);
                            dropped(pd, p, tape.drop, at);
                            // dV = P'ᵀ dO; dP' = dO Vᵀ.
                            let dvh = dv_ptr.0.add(kr.start * d + col);
                            gemm_strided((lk, hd, lq), dvh, k_rs, pd.as_ptr(), (1, lk), doh, (q_rs, 1), 1.0);
                            gemm_strided((lq, lk, hd), ds.as_mut_ptr(), lk, doh, (q_rs, 1), vh, (1, k_rs), 1.0);
                        }
                        // Through the dropout and the softmax: dS = P (dP − Σ P dP) / √d.
                        for i in 0..lq {
                            let (row, pr) = (&mut ds[i * lk..(i + 1) * lk], &p[i * lk..(i + 1) * lk]);
                            if let Some(m) = tape.drop {
                                row.iter_mut().enumerate().for_each(|(j, x)| *x *= m.factor(at + i * lk + j));
                            }
                            let sum: f32 = row.iter().zip(pr).map(|(a, b)| a * b).sum();
                            row.iter_mut().zip(pr).for_each(|(x, p)| *x = p * (*x - sum) * scale);
                        }
                        unsafe {
                            let (qh, kh) = (q.as_ptr().add(qr.start * d + col), k.as_ptr().add(kr.start * d + col));
                            // dQ = dS K; dK = dSᵀ Q.
                            let dqh = dq_ptr.0.add(qr.start * d + col);
                            gemm_strided((lq, hd, lk), dqh, q_rs, ds.as_ptr(), (lk, 1), kh, (k_rs, 1), 1.0);
                            let dkh = dk_ptr.0.add(kr.start * d + col);
                            gemm_strided((lk, hd, lq), dkh, k_rs, ds.as_ptr(), (1, lk), qh, (q_rs, 1), 1.0);
                        }
                    }
                });
            }
            let (vt, ds) = (&mut vt[..hd * kr.len], &mut ds[..kr.len]);
            wide_simd(|| {
                for h in 0..heads {
                    if kr.len >= TRANSPOSE_FROM {
                        transpose_head(vt, v, kr, d, h * hd, hd);
                    }
                    for i in 0..qr.len {
                        let at = off + (h * qr.len + i) * kr.len;
                        let p = &tape.probs[at..at + kr.len];
                        let doi = &dout[qr.at(i) * d + h * hd..][..hd];
                        // dP' = dO·Vᵀ, then through the dropout and the softmax.
                        scores(ds, doi, vt, v, kr, d, h * hd);
                        let mut sum = 0f32;
                        for (j, (&pj, dsj)) in p.iter().zip(ds.iter_mut()).enumerate() {
                            let f = tape.drop.map_or(1.0, |m| m.factor(at + j));
                            // SAFETY: group g's key rows belong to it alone.
                            axpy(unsafe { dv_ptr.slice(kr.at(j) * d + h * hd, hd) }, pj * f, doi);
                            *dsj *= f;
                            sum += pj * *dsj;
                        }
                        let qi = &q[qr.at(i) * d + h * hd..][..hd];
                        let dqi = unsafe { dq_ptr.slice(qr.at(i) * d + h * hd, hd) };
                        for (j, &pj) in p.iter().enumerate() {
                            let s = pj * (ds[j] - sum) * scale;
                            let key = kr.at(j) * d + h * hd;
                            axpy(dqi, s, &k[key..key + hd]);
                            axpy(unsafe { dk_ptr.slice(key, hd) }, s, qi);
                        }
                    }
                }
            })
        },
    );
    (dq, dk, dv)
}
