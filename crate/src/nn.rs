//! Building blocks shared by the networks (VAE, denoiser, text encoder).
//!
//! GELU is the one op here: burn's CPU backends evaluate it element by
//! element through libm's `erff` (about 8 ns a value: a fifth of a
//! paper-preset denoiser forward, `examples/profile_denoiser.rs`). On a
//! plain CPU device (flex or ndarray, no autodiff) it runs here as one pass
//! of a branch-free rational erf that the compiler vectorizes. Everywhere
//! else (WebGPU, training under autodiff) it is burn's own op.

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
            values.iter_mut().for_each(|v| *v = 0.5 * *v * (1.0 + erf(*v * std::f32::consts::FRAC_1_SQRT_2)));
            Tensor::from_data(data, &device)
        }
        Err(_) => activation::gelu(Tensor::from_data(data, &device)),
    }
}

#[allow(deprecated)]
fn is_plain_cpu(device: &Device) -> bool {
    // Equality looks through autodiff, hence the first test.
    !device.is_autodiff() && (*device == Device::flex() || *device == Device::ndarray())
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
    fn under_autodiff_gelu_keeps_its_gradient() {
        let device = Device::flex().autodiff();
        let x = Tensor::<1>::from_data(TensorData::new(vec![-1.0f32, 0.0, 2.0], [3]), &device).require_grad();
        let grads = gelu(x.clone()).sum().backward();
        let g = x.grad(&grads).expect("a gradient").into_data().try_to_vec::<f32>().unwrap();
        // d/dx x·Φ(x) = Φ(x) + x·φ(x): 0.5 at 0.
        assert!((g[1] - 0.5).abs() < 1e-6 && g[0] < 0.0 && g[2] > 1.0, "{g:?}");
    }
}
