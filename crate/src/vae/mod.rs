//! SALAD's skeleto-temporal VAE (Hong et al., CVPR 2025, Sec. 3.1): motion
//! features `[B, N, 263]` to latents `[B, N/4, 7, C]` — one C-vector per body
//! part every four frames — and back.
//!
//! - [`config`]: the hyper-parameters and their presets;
//! - [`joints`]: joint-wise input/output MLPs and the per-part latent head;
//! - [`conv`]: SkelConv, TempConv, STConv, ResSTConv;
//! - [`pool`]: STPool / STUnpool over the 22 → 12 → 7 hierarchy;
//! - [`model`]: the VAE; [`store`]: its weights file (also in wasm);
//! - [`loss`]: the training objective; [`eval`]: reconstruction and MPJPE;
//! - `train`: its part of the shared training loop (feature `train`).

pub mod config;
pub mod conv;
pub mod eval;
pub mod joints;
pub mod loss;
pub mod model;
pub mod pool;
pub mod store;
#[cfg(feature = "train")]
pub mod train;

#[cfg(all(test, feature = "train"))]
pub(crate) mod train_tests;

pub use config::VaeConfig;
pub use eval::{decode_features, encode_features, mpjpe_mm, reconstruct, validate, ValStats};
pub use loss::{vae_loss, LossValues, LossWeights, VaeLoss};
pub use model::{reparameterize, Vae, VaeOutput, TIME_DOWNSAMPLE};
#[cfg(feature = "train")]
pub use train::{train, train_on, TrainConfig, TrainReport, VaeData};

/// Errors of the VAE: bad shapes, bad configs, bad weights files.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum VaeError {
    #[error("VAE input shape: {0}")]
    Shape(String),
    #[error("VAE config: {0}")]
    Config(String),
    #[error("VAE weights: {0}")]
    Format(String),
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use burn::module::Module;
    use burn::tensor::{Device, Distribution, Tensor};
    use rand::SeedableRng;

    pub fn device() -> Device {
        Device::flex()
    }

    pub fn to_vec<const D: usize, K: burn::tensor::kind::Basic>(t: Tensor<D, K>) -> Vec<f32> {
        t.into_data().try_into_vec_as::<f32>().unwrap()
    }

    pub fn assert_close(got: &[f32], want: &[f32], tol: f32) {
        assert_eq!(got.len(), want.len(), "lengths differ");
        for (i, (g, w)) in got.iter().zip(want).enumerate() {
            assert!((g - w).abs() <= tol * (1.0 + w.abs()), "[{i}]: got {g}, want {w}");
        }
    }

    /// Parameters of the official VAE with the paper preset (C = 32), by hand:
    ///
    /// - joint input MLPs `Linear(D_j, C), Linear(C, C)`: root (7) 256 + 1056,
    ///   4 contact joints (13) 448 + 1056, 17 others (12) 416 + 1056
    ///   = 1312 + 6016 + 25024 = 32 352;
    /// - ResSTConv = 2 STConv; STConv = GraphConv (2 × Linear(C, C): 2112) +
    ///   Conv1d(C, C, 3) (3072 + 32 bias = 3104) = 5216; a block 10 432;
    ///   2 blocks × 2 levels × (encoder + decoder) = 8 blocks = 83 456;
    /// - latent head `MultiLinear(C, 2C, 7)`: 7·32·64 + 7·64 = 14 784;
    /// - joint output MLPs `Linear(C, C), Linear(C, D_j)`: 22 · 1056 + 33 · 263
    ///   = 23 232 + 8 679 = 31 911.
    ///
    /// Total 162 503 trainable parameters. `train_vae.py` prints 0.168223 M
    /// because its count also includes the frozen `nn.Parameter` buffers
    /// (8 adjacencies 22×22, 8 of 12×12, pool and unpool matrices 2 × (264 +
    /// 84)): 3 872 + 1 152 + 696 = 5 720. Here those are constants, not parameters.
    const OFFICIAL_TRAINABLE: usize = 32_352 + 83_456 + 14_784 + 31_911;

    #[test]
    fn paper_preset_parameter_count() {
        let vae = Vae::new(&VaeConfig::paper(), &device()).unwrap();
        let n = vae.num_params();
        println!("VAE (paper preset): {n} parameters = {:.4} M", n as f64 / 1e6);
        assert_eq!(OFFICIAL_TRAINABLE, 162_503);
        assert_eq!(n, OFFICIAL_TRAINABLE);
        assert_eq!(vae.joint_enc.num_params(), 32_352);
        assert_eq!(vae.dist.num_params(), 14_784);
        assert_eq!(vae.joint_dec.num_params(), 31_911);
    }

    fn shapes_for(n: usize) {
        let dev = device();
        let vae = Vae::new(&VaeConfig::paper(), &dev).unwrap();
        let x = Tensor::<3>::random([2, n, 263], Distribution::Normal(0.0, 1.0), &dev);
        let mut h = vae.joint_enc.forward(x.clone());
        assert_eq!(h.dims(), [2, n, 22, 32]);
        let mut want = [(n, 22), (n / 2, 12), (n / 4, 7)].into_iter();
        want.next();
        for level in &vae.down {
            let [_, t, j, _] = h.dims();
            for block in &level.blocks {
                h = block.forward(h);
                assert_eq!(h.dims(), [2, t, j, 32]);
            }
            h = level.pool.forward(h);
            let (t, j) = want.next().unwrap();
            assert_eq!(h.dims(), [2, t, j, 32]);
        }
        let (mu, logvar) = vae.encode(x.clone()).unwrap();
        assert_eq!(mu.dims(), [2, n / 4, 7, 32]);
        assert_eq!(logvar.dims(), [2, n / 4, 7, 32]);
        let mut h = mu.clone();
        for (level, (t, j)) in vae.up.iter().zip([(n / 2, 12), (n, 22)]) {
            h = level.unpool.forward(h);
            assert_eq!(h.dims(), [2, t, j, 32]);
            for block in &level.blocks {
                h = block.forward(h);
                assert_eq!(h.dims(), [2, t, j, 32]);
            }
        }
        assert_eq!(vae.joint_dec.forward(h).dims(), [2, n, 263]);
        let mut rng = rand::rngs::ChaCha8Rng::seed_from_u64(1);
        let out = vae.forward(x, &mut rng).unwrap();
        assert_eq!(out.recon.dims(), [2, n, 263]);
        assert!(to_vec(out.recon).iter().all(|v| v.is_finite()));
    }

    #[test]
    fn shapes_through_every_layer_n64() {
        shapes_for(64);
    }

    #[test]
    fn shapes_through_every_layer_n196() {
        shapes_for(196);
    }

    #[test]
    fn bad_lengths_and_dims_are_errors() {
        let dev = device();
        let vae = Vae::new(&VaeConfig::paper(), &dev).unwrap();
        for n in [0usize, 1, 2, 63, 65, 66, 197] {
            let err = vae.encode(Tensor::zeros([1, n, 263], &dev)).unwrap_err();
            assert!(matches!(err, VaeError::Shape(_)), "{n}");
            assert!(err.to_string().contains("multiple of 4"), "{err}");
        }
        let err = vae.encode(Tensor::zeros([1, 64, 251], &dev)).unwrap_err();
        assert!(err.to_string().contains("251"), "{err}");
        assert!(vae.decode(Tensor::zeros([1, 16, 6, 32], &dev)).is_err());
        assert!(vae.decode(Tensor::zeros([1, 16, 7, 16], &dev)).is_err());
        assert!(Vae::new(&VaeConfig { kernel_size: 4, ..VaeConfig::paper() }, &dev).is_err());
    }

    #[test]
    fn posterior_mean_decode_is_deterministic_without_autodiff() {
        // Dropout is off outside training, so decoding μ twice gives the same motion.
        let dev = device();
        let vae = Vae::new(&VaeConfig::paper(), &dev).unwrap();
        let x = Tensor::<3>::random([1, 16, 263], Distribution::Normal(0.0, 1.0), &dev);
        let (mu, _) = vae.encode(x).unwrap();
        let a = to_vec(vae.decode(mu.clone()).unwrap());
        let b = to_vec(vae.decode(mu).unwrap());
        assert_eq!(a, b);
    }
}
