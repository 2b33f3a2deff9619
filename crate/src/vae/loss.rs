//! Training objective (`VAETrainer.train_forward` of `models/vae/trainer.py`):
//!
//! `L = SmoothL1(x̂, x) + λ_pos SmoothL1(x̂_ric, x_ric) + λ_vel SmoothL1(x̂_vel, x_vel) + λ_kl KL`
//!
//! on normalised features. The official "position" term compares the ric
//! slice of the features directly (no forward kinematics), and the velocity
//! term the local-velocity slice (all 22 joints, root included).

use burn::tensor::Tensor;
use serde::{Deserialize, Serialize};

use super::model::VaeOutput;
use crate::motion::Layout;

/// Loss weights; the defaults are the official ones.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LossWeights {
    pub pos: f32,
    pub vel: f32,
    pub kl: f32,
}

impl Default for LossWeights {
    fn default() -> Self {
        LossWeights { pos: 0.5, vel: 0.5, kl: 0.02 }
    }
}

/// The total (to differentiate) and its terms (to log).
#[derive(Debug, Clone)]
pub struct VaeLoss {
    pub total: Tensor<1>,
    pub recon: Tensor<1>,
    pub pos: Tensor<1>,
    pub vel: Tensor<1>,
    pub kl: Tensor<1>,
}

/// Terms of a [`VaeLoss`] as numbers.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct LossValues {
    pub total: f32,
    pub recon: f32,
    pub pos: f32,
    pub vel: f32,
    pub kl: f32,
}

impl VaeLoss {
    /// Reads the five scalars back from the device in one go.
    pub fn values(&self) -> LossValues {
        let all = Tensor::cat(
            vec![self.total.clone(), self.recon.clone(), self.pos.clone(), self.vel.clone(), self.kl.clone()],
            0,
        );
        let v: Vec<f32> = all.into_data().try_into_vec_as::<f32>().unwrap_or_default();
        match v[..] {
            [total, recon, pos, vel, kl] => LossValues { total, recon, pos, vel, kl },
            _ => LossValues::default(),
        }
    }
}

/// Mean Smooth-L1 with β = 1 (torch's `SmoothL1Loss()`):
/// `0.5 d²` for `|d| < 1`, `|d| - 0.5` beyond.
pub fn smooth_l1<const D: usize>(pred: Tensor<D>, target: Tensor<D>) -> Tensor<1> {
    let a = (pred - target).abs();
    // With q = min(|d|, 1): q (|d| - q/2) is both branches at once.
    let q = a.clone().clamp_max(1.0);
    (q.clone() * (a - q * 0.5)).mean()
}

/// `0.5 · mean(μ² + σ² - log σ² - 1)`, the official (per-element mean) KL to N(0, I).
pub fn kl_divergence(mu: Tensor<4>, logvar: Tensor<4>) -> Tensor<1> {
    ((mu.powi_scalar(2) + logvar.clone().exp() - logvar - 1.0) * 0.5).mean()
}

/// The VAE loss of `out` against the normalised input `x: [B, N, 263]`.
pub fn vae_loss(out: &VaeOutput, x: Tensor<3>, weights: &LossWeights, joints: usize) -> VaeLoss {
    let layout = Layout::new(joints);
    let slice = |t: Tensor<3>, r: std::ops::Range<usize>| t.narrow(2, r.start, r.len());
    let recon = smooth_l1(out.recon.clone(), x.clone());
    let pos = smooth_l1(slice(out.recon.clone(), layout.ric()), slice(x.clone(), layout.ric()));
    let vel = smooth_l1(slice(out.recon.clone(), layout.vel()), slice(x, layout.vel()));
    let kl = kl_divergence(out.mu.clone(), out.logvar.clone());
    let total = recon.clone() + pos.clone() * weights.pos + vel.clone() * weights.vel + kl.clone() * weights.kl;
    VaeLoss { total, recon, pos, vel, kl }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vae::tests::{assert_close, device, to_vec};
    use burn::tensor::TensorData;

    #[test]
    fn smooth_l1_matches_torch() {
        let dev = device();
        let p = Tensor::<1>::from_data(TensorData::new(vec![0.0f32, 0.5, 3.0, -2.0], [4]), &dev);
        let t = Tensor::<1>::zeros([4], &dev);
        // torch.nn.SmoothL1Loss()(p, 0) = mean(0, 0.125, 2.5, 1.5) = 1.03125.
        assert_close(&to_vec(smooth_l1(p, t)), &[1.03125], 1e-6);
    }

    #[test]
    fn kl_is_zero_at_the_prior() {
        let dev = device();
        let z = Tensor::<4>::zeros([1, 2, 7, 4], &dev);
        assert_close(&to_vec(kl_divergence(z.clone(), z.clone())), &[0.0], 1e-7);
        // μ = 1, log σ² = 0: 0.5 · 1.
        assert_close(&to_vec(kl_divergence(z.clone() + 1.0, z)), &[0.5], 1e-6);
    }
}
