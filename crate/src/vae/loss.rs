//! Training objective (`VAETrainer.train_forward` of `models/vae/trainer.py`):
//!
//! `L = SmoothL1(x̂, x) + λ_pos SmoothL1(x̂_ric, x_ric) + λ_vel SmoothL1(x̂_vel, x_vel) + λ_kl KL`
//!
//! on normalised features. The official "position" term compares the ric
//! slice of the features directly (no forward kinematics), and the velocity
//! term the local-velocity slice (all 22 joints, root included).
//!
//! This project adds an optional heading term, `λ_head SmoothL1(Σ x̂_0, Σ x_0)`
//! over time: the root's rotational velocity integrated, as `recover_root`
//! integrates it. Every per-frame term leaves a small bias in that velocity
//! free to accumulate into a turned body, which no per-frame loss sees and
//! MPJPE does (7 of 27 mm on the test split, `salad eval-vae`; a 900-step
//! fine-tune at λ_head = 0.5 took it to 4 of 25 mm). Off (0) by default, as
//! in the official objective.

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
    #[serde(default)]
    pub heading: f32,
}

impl Default for LossWeights {
    fn default() -> Self {
        LossWeights { pos: 0.5, vel: 0.5, kl: 0.02, heading: 0.0 }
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
    pub heading: Tensor<1>,
}

/// Terms of a [`VaeLoss`] as numbers.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct LossValues {
    pub total: f32,
    pub recon: f32,
    pub pos: f32,
    pub vel: f32,
    pub kl: f32,
    #[serde(default)]
    pub heading: f32,
}

impl LossValues {
    /// Term-wise sum, for means over batches.
    pub fn add(&mut self, b: &LossValues) {
        self.total += b.total;
        self.recon += b.recon;
        self.pos += b.pos;
        self.vel += b.vel;
        self.kl += b.kl;
        self.heading += b.heading;
    }

    pub fn scaled(&self, s: f32) -> LossValues {
        LossValues {
            total: self.total * s,
            recon: self.recon * s,
            pos: self.pos * s,
            vel: self.vel * s,
            kl: self.kl * s,
            heading: self.heading * s,
        }
    }
}

impl VaeLoss {
    /// Reads the six scalars back from the device in one go.
    pub fn values(&self) -> LossValues {
        let all = Tensor::cat(
            vec![
                self.total.clone(),
                self.recon.clone(),
                self.pos.clone(),
                self.vel.clone(),
                self.kl.clone(),
                self.heading.clone(),
            ],
            0,
        );
        let v: Vec<f32> = all.into_data().try_into_vec_as::<f32>().unwrap_or_default();
        match v[..] {
            [total, recon, pos, vel, kl, heading] => LossValues { total, recon, pos, vel, kl, heading },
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
    let vel = smooth_l1(slice(out.recon.clone(), layout.vel()), slice(x.clone(), layout.vel()));
    let heading = heading_drift(slice(out.recon.clone(), 0..1), slice(x, 0..1));
    let kl = kl_divergence(out.mu.clone(), out.logvar.clone());
    let total = recon.clone()
        + pos.clone() * weights.pos
        + vel.clone() * weights.vel
        + kl.clone() * weights.kl
        + heading.clone() * weights.heading;
    VaeLoss { total, recon, pos, vel, kl, heading }
}

/// Smooth-L1 between the running sums over time (dim 1) of two [B, N, 1]
/// rotational velocities (normalised: the mean cancels in the difference).
pub fn heading_drift(pred: Tensor<3>, target: Tensor<3>) -> Tensor<1> {
    smooth_l1(pred.cumsum(1), target.cumsum(1))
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
    fn heading_drift_grows_with_a_constant_bias_and_not_with_noise() {
        let dev = device();
        let x = Tensor::<3>::zeros([1, 8, 1], &dev);
        assert_close(&to_vec(heading_drift(x.clone(), x.clone())), &[0.0], 1e-7);
        // A bias of 0.1 a frame accumulates to 0.1 t: mean of 0.5 (0.1 t)² for t = 1..8 (all below 1).
        let want = (1..=8).map(|t| 0.5 * (0.1 * t as f64).powi(2)).sum::<f64>() / 8.0;
        assert_close(&to_vec(heading_drift(x.clone() + 0.1, x.clone())), &[want as f32], 1e-6);
        // Alternating ±0.1 cancels in the sum: at most 0.1 off at any frame, four times smaller.
        let alt = Tensor::<3>::from_data(
            TensorData::new((0..8).map(|t| if t % 2 == 0 { 0.1f32 } else { -0.1 }).collect::<Vec<_>>(), [1, 8, 1]),
            &dev,
        );
        let noise = to_vec(heading_drift(alt, x))[0];
        assert!(noise < 0.25 * want as f32, "{noise} against {want}");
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
