//! Building blocks shared by the networks (VAE, denoiser, text encoder).
//!
//! GELU and the attention softmax are the two ops here. burn's CPU backends
//! evaluate GELU element by element through libm's `erff` (about 8 ns a
//! value: a fifth of a paper-preset denoiser forward,
//! `examples/profile_denoiser.rs`), and the attention weights
//! softmax(S / √d + mask) as seven passes over the scores, one of them libm's
//! `expf`. On a plain CPU device (flex or ndarray, no autodiff) each runs
//! here as a few passes of branch-free polynomials that the compiler
//! vectorizes (with AVX2 where the CPU has it, `wide_simd`). Everywhere else
//! (WebGPU, training under autodiff) they are burn's own ops.

use burn::tensor::activation;
use burn::tensor::{DType, Device, Tensor};

/// Exact GELU, x·Φ(x) = x/2·(1 + erf(x/√2)). Give it a tensor nothing else
/// holds (a layer's output): the CPU path reads the buffer out and back, and
/// burn-ndarray copies a shared one element by element.
pub fn gelu<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    let device = x.device();
    if !is_plain_cpu(&device) || x.dtype() != DType::F32 {
        return activation::gelu(x);
    }
    let mut data = x.into_data();
    match data.as_mut_slice::<f32>() {
        Ok(values) => {
            wide_simd(|| gelu_in_place(values));
            Tensor::from_data(data, &device)
        }
        Err(_) => activation::gelu(Tensor::from_data(data, &device)),
    }
}

#[inline(always)]
fn gelu_in_place(values: &mut [f32]) {
    values.iter_mut().for_each(|v| *v = 0.5 * *v * (1.0 + erf(*v * std::f32::consts::FRAC_1_SQRT_2)));
}

#[allow(deprecated)]
pub(crate) fn is_plain_cpu(device: &Device) -> bool {
    // Equality looks through autodiff, hence the first test.
    !device.is_autodiff() && (*device == Device::flex() || *device == Device::ndarray())
}

/// Runs `f` compiled for AVX2 where the CPU has it. Native builds target
/// baseline x86-64 (SSE2, 4 lanes), which halves the speed of the loops
/// here; burn's matmuls pick their kernels at run time the same way. Only
/// plain adds and multiplies (no FMA): both paths give the same bits.
#[inline(always)]
pub fn wide_simd<R>(f: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        #[target_feature(enable = "avx2")]
        unsafe fn avx2<R>(f: impl FnOnce() -> R) -> R {
            f()
        }
        // SAFETY: the CPU was just found to have AVX2.
        return unsafe { avx2(f) };
    }
    f()
}

/// softmax(scores / divisor + mask) over the last axis: attention weights
/// from raw scores `[N, H, Lq, Lk]` and an additive key mask `[N or 1, 1, 1, Lk]`.
pub fn attention_softmax(scores: Tensor<4>, divisor: f64, mask: Option<Tensor<4>>) -> Tensor<4> {
    let device = scores.device();
    let [n, h, lq, lk] = scores.dims();
    let key_mask =
        |m: &Tensor<4>| m.dtype() == DType::F32 && matches!(m.dims(), [r, 1, 1, l] if (r == n || r == 1) && l == lk);
    if !is_plain_cpu(&device) || scores.dtype() != DType::F32 || !mask.as_ref().is_none_or(key_mask) {
        return softmax_of(scores, divisor, mask);
    }
    let mask_rows = mask.as_ref().map_or(1, |m| m.dims()[0]);
    let mask = mask.map(|m| m.into_data());
    let keys = match mask.as_ref().map(|m| m.as_slice::<f32>()).transpose() {
        Ok(k) => k,
        Err(_) => return softmax_of(scores, divisor, mask.map(|m| Tensor::from_data(m, &device))),
    };
    let mut data = scores.into_data();
    let values = match data.as_mut_slice::<f32>() {
        Ok(v) => v,
        Err(_) => {
            return softmax_of(Tensor::from_data(data, &device), divisor, mask.map(|m| Tensor::from_data(m, &device)))
        }
    };
    let inv_div = 1.0 / divisor as f32;
    const ROWS: usize = 256;
    let softmax_rows = |(block, rows): (usize, &mut [f32])| {
        let mask_of = |i: usize| {
            let b = if mask_rows == 1 { 0 } else { (block * ROWS + i) / (h * lq) };
            keys.map(|m| &m[b * lk..(b + 1) * lk])
        };
        wide_simd(|| softmax_block(rows, lk, inv_div, mask_of))
    };
    // Blocks of rows in parallel natively: one batch of a lockstep edit has every core free.
    #[cfg(not(target_arch = "wasm32"))]
    {
        use rayon::prelude::*;
        values.par_chunks_mut(ROWS * lk).enumerate().for_each(softmax_rows);
    }
    #[cfg(target_arch = "wasm32")]
    values.chunks_mut(ROWS * lk).enumerate().for_each(softmax_rows);
    Tensor::from_data(data, &device)
}

/// Rows of `lk` in place: x·inv_div + mask, then softmax. The exp runs over
/// the whole block at once, so it vectorizes however short the rows are (the
/// skeletal attention's have 7 keys); the sums and maxima run over eight
/// lanes, as a float fold is a serial chain.
#[inline(always)]
fn softmax_block<'m>(rows: &mut [f32], lk: usize, inv_div: f32, mask_of: impl Fn(usize) -> Option<&'m [f32]>) {
    for (i, row) in rows.chunks_exact_mut(lk).enumerate() {
        match mask_of(i) {
            Some(m) => row.iter_mut().zip(m).for_each(|(x, m)| *x = *x * inv_div + m),
            None => row.iter_mut().for_each(|x| *x *= inv_div),
        }
        let max = lanes(row, f32::NEG_INFINITY, f32::max);
        row.iter_mut().for_each(|x| *x -= max);
    }
    rows.iter_mut().for_each(|x| *x = exp(*x));
    for row in rows.chunks_exact_mut(lk) {
        let inv_sum = 1.0 / lanes(row, 0.0, |a, b| a + b);
        row.iter_mut().for_each(|x| *x *= inv_sum);
    }
}

/// A reduction over eight lanes, then across them.
#[inline(always)]
fn lanes(row: &[f32], init: f32, op: impl Fn(f32, f32) -> f32) -> f32 {
    let mut acc = [init; 8];
    let chunks = row.chunks_exact(8);
    let tail = chunks.remainder().iter().fold(init, |a, &b| op(a, b));
    for c in chunks {
        for i in 0..8 {
            acc[i] = op(acc[i], c[i]);
        }
    }
    acc.iter().fold(tail, |a, &b| op(a, b))
}

/// The same through burn's ops.
fn softmax_of(scores: Tensor<4>, divisor: f64, mask: Option<Tensor<4>>) -> Tensor<4> {
    let s = scores / divisor;
    activation::softmax(
        match mask {
            Some(m) => s + m,
            None => s,
        },
        3,
    )
}

/// eˣ in f32: 2ⁿ·e^r with n = round(x·log₂e), |r| ≤ ln2/2, e^r by Cephes
/// `expf`'s polynomial (within 1.2e-7 of libm's, relative: tested below).
/// Below −87.3 (where eˣ leaves the normal floats) it is exactly 0, so masked
/// keys (−1e9) get no weight at all.
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    // 1.5·2²³: adding it rounds to an integer held in the low mantissa bits.
    const ROUND: f32 = 12_582_912.0;
    let xc = x.clamp(-87.3, 88.0);
    let t = xc * std::f32::consts::LOG2_E + ROUND;
    let n = t - ROUND;
    let r = xc - n * 0.693_359_4 - n * -2.121_944_4e-4;
    let p = 1.987_569_1e-4_f32;
    let p = p * r + 1.398_199_9e-3;
    let p = p * r + 8.333_452e-3;
    let p = p * r + 4.166_579_6e-2;
    let p = p * r + 1.666_666_5e-1;
    let p = p * r + 5e-1;
    let e = p * r * r + r + 1.0;
    let two_n = f32::from_bits(t.to_bits().wrapping_sub(ROUND.to_bits()).wrapping_add(127) << 23);
    if x < -87.3 {
        0.0
    } else {
        e * two_n
    }
}

/// erf in f32 as a ratio of odd and even polynomials on [−4, 4] (beyond it
/// erf is ±1 in f32): the coefficients of Eigen's and XLA's `erf` float
/// kernels. Largest error against libm's `erff` 3.6e-7 (tested below).
#[inline(always)]
pub fn erf(x: f32) -> f32 {
    let x = x.clamp(-4.0, 4.0);
    let x2 = x * x;
    let p = -2.726_142_3e-10_f32;
    let p = p * x2 + 2.770_681_4e-8;
    let p = p * x2 - 2.101_024e-6;
    let p = p * x2 - 5.692_506_4e-5;
    let p = p * x2 - 7.349_906_3e-4;
    let p = p * x2 - 2.954_600_1e-3;
    let p = p * x2 - 1.609_603_3e-2;
    let q = -1.456_607_2e-5_f32;
    let q = q * x2 - 2.133_740_6e-4;
    let q = q * x2 - 1.682_827e-3;
    let q = q * x2 - 7.373_329_2e-3;
    let q = q * x2 - 1.426_474e-2;
    x * p / q
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::TensorData;

    fn grid() -> Vec<f32> {
        (0..=24_000).map(|i| (i as f32 - 12_000.0) * 5e-4).collect()
    }

    #[test]
    fn erf_matches_libm_to_4e_7() {
        let worst = grid().iter().map(|&x| (erf(x) - libm_erf(x)).abs()).fold(0.0f32, f32::max);
        assert!(worst < 4e-7, "largest erf error {worst:e}");
        assert_eq!(erf(0.0), 0.0);
        assert_eq!(erf(9.0), erf(4.0));
        assert!((erf(4.0) - 1.0).abs() < 4e-7);
    }

    /// burn's own erf on the flex device (libm's `erff`) as the reference.
    fn libm_erf(x: f32) -> f32 {
        let t = Tensor::<1>::from_data(TensorData::new(vec![x], [1]), &Device::flex());
        t.erf().into_data().try_to_vec::<f32>().unwrap()[0]
    }

    #[test]
    fn the_fast_path_agrees_with_burns_gelu_on_both_cpu_backends() {
        #[allow(deprecated)]
        for device in [Device::flex(), Device::ndarray()] {
            let x = Tensor::<2>::from_data(TensorData::new(grid(), [1, 24_001]), &device);
            let fast = gelu(x.clone()).into_data().try_to_vec::<f32>().unwrap();
            let reference = activation::gelu(x).into_data().try_to_vec::<f32>().unwrap();
            let worst = fast.iter().zip(&reference).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
            assert!(worst < 2e-6, "{device:?}: largest GELU difference {worst:e}");
        }
    }

    #[test]
    fn exp_matches_libm_to_3e_7_relative() {
        let xs: Vec<f32> = (0..=175_300).map(|i| -87.3 + i as f32 * 1e-3).collect();
        let t = Tensor::<1>::from_data(TensorData::new(xs.clone(), [xs.len()]), &Device::flex());
        let libm = t.exp().into_data().try_to_vec::<f32>().unwrap();
        let worst = xs.iter().zip(&libm).map(|(&x, &e)| ((exp(x) - e) / e).abs()).fold(0.0f32, f32::max);
        println!("largest relative exp error {worst:e}");
        assert!(worst < 3e-7, "largest relative exp error {worst:e}");
        assert_eq!(exp(0.0), 1.0);
        assert_eq!(exp(-1e9), 0.0, "a masked key must get no weight");
        assert_eq!(exp(f32::NEG_INFINITY), 0.0);
    }

    #[test]
    fn attention_softmax_agrees_with_burns_on_both_cpu_backends() {
        use burn::tensor::Distribution;
        #[allow(deprecated)]
        for device in [Device::flex(), Device::ndarray()] {
            // 3 × 4 × 50 = 600 rows: blocks of 256 rows cross the masks' rows.
            let scores = Tensor::<4>::random([3, 4, 50, 6], Distribution::Normal(0.0, 4.0), &device);
            let lengths = [6, 4, 1];
            let keys: Vec<f32> =
                lengths.iter().flat_map(|&l| (0..6).map(move |i| if i < l { 0.0 } else { -1e9 })).collect();
            let per_row = Tensor::<4>::from_data(TensorData::new(keys, [3, 1, 1, 6]), &device);
            let shared = per_row.clone().narrow(0, 1, 1);
            for mask in [None, Some(per_row), Some(shared)] {
                let fast = attention_softmax(scores.clone(), 2.0, mask.clone());
                let reference = softmax_of(scores.clone(), 2.0, mask.clone());
                let d: f32 = (fast.clone() - reference).abs().max().into_scalar();
                assert!(d < 1e-6, "{device:?}: largest difference {d:e}");
                if let Some(m) = mask {
                    let masked: f32 = (fast * m.equal_elem(-1e9).float()).abs().max().into_scalar();
                    assert_eq!(masked, 0.0, "a masked key got weight");
                }
            }
        }
    }

    #[test]
    fn avx2_and_baseline_simd_give_the_same_bits() {
        let values: Vec<f32> = grid().iter().map(|x| x * 7.0).collect();
        let mask: Vec<f32> = (0..7).map(|i| if i < 5 { 0.0 } else { -1e9 }).collect();
        // Generic, not `dyn`: the pass must inline into the AVX2 function.
        fn run(rows: &[f32], wide: bool, f: impl Fn(&mut [f32])) -> Vec<u32> {
            let mut v = rows.to_vec();
            if wide {
                wide_simd(|| f(&mut v))
            } else {
                f(&mut v)
            }
            v.iter().map(|x| x.to_bits()).collect()
        }
        let rows = &values[..values.len() / 7 * 7];
        let softmax = |v: &mut [f32]| softmax_block(v, 7, 0.3, |i| (i % 2 == 0).then_some(&mask[..]));
        assert_eq!(run(rows, true, softmax), run(rows, false, softmax));
        assert_eq!(run(rows, true, gelu_in_place), run(rows, false, gelu_in_place));
    }

    #[test]
    #[cfg(feature = "train")]
    fn under_autodiff_gelu_keeps_its_gradient() {
        let device = Device::flex().autodiff();
        let x = Tensor::<1>::from_data(TensorData::new(vec![-1.0f32, 0.0, 2.0], [3]), &device).require_grad();
        let grads = gelu(x.clone()).sum().backward();
        let g = x.grad(&grads).expect("a gradient").into_data().try_to_vec::<f32>().unwrap();
        // d/dx x·Φ(x) = Φ(x) + x·φ(x): 0.5 at 0.
        assert!((g[1] - 0.5).abs() < 1e-6 && g[0] < 0.0 && g[2] > 1.0, "{g:?}");
    }
}
