//! "Scaled linear" noise schedule (Stable Diffusion's, SALAD's default):
//! β_t = (√β_1 + (t−1)/(T−1)·(√β_T − √β_1))², ᾱ_t = Π (1 − β_s).
//! Timesteps are 0-based here, as in diffusers: index 0 is the paper's t = 1.

use burn::tensor::{Device, Tensor, TensorData};

#[derive(Debug, Clone, PartialEq)]
pub struct NoiseSchedule {
    pub betas: Vec<f64>,
    pub alphas_cumprod: Vec<f64>,
}

impl NoiseSchedule {
    pub fn scaled_linear(num_steps: usize, beta_start: f64, beta_end: f64) -> Self {
        let (a, b) = (beta_start.sqrt(), beta_end.sqrt());
        let betas: Vec<f64> = (0..num_steps)
            .map(|i| {
                let s = if num_steps > 1 { i as f64 / (num_steps - 1) as f64 } else { 0.0 };
                (a + s * (b - a)).powi(2)
            })
            .collect();
        let mut acc = 1.0;
        let alphas_cumprod = betas
            .iter()
            .map(|b| {
                acc *= 1.0 - b;
                acc
            })
            .collect();
        NoiseSchedule { betas, alphas_cumprod }
    }

    /// SALAD's schedule: T = 1000, β from 0.00085 to 0.012.
    pub fn salad() -> Self {
        Self::scaled_linear(1000, 0.00085, 0.012)
    }

    pub fn num_steps(&self) -> usize {
        self.betas.len()
    }

    /// √ᾱ_t and √(1−ᾱ_t) of each timestep, as [B, 1, 1, 1] tensors.
    fn coefficients(&self, t: &[usize], device: &Device) -> (Tensor<4>, Tensor<4>) {
        let sa: Vec<f32> = t.iter().map(|&t| self.alphas_cumprod[t].sqrt() as f32).collect();
        let sb: Vec<f32> = t.iter().map(|&t| (1.0 - self.alphas_cumprod[t]).sqrt() as f32).collect();
        let n = t.len();
        (
            Tensor::from_data(TensorData::new(sa, [n, 1, 1, 1]), device),
            Tensor::from_data(TensorData::new(sb, [n, 1, 1, 1]), device),
        )
    }

    /// Forward noising: x_t = √ᾱ x_0 + √(1−ᾱ) ε.
    pub fn add_noise(&self, x0: Tensor<4>, noise: Tensor<4>, t: &[usize]) -> Tensor<4> {
        let (a, b) = self.coefficients(t, &x0.device());
        x0 * a + noise * b
    }

    /// Forward noising of a noisy `x` from timestep `from` on to the noisier `to`:
    /// x_to = √(ᾱ_to/ᾱ_from) x_from + √(1 − ᾱ_to/ᾱ_from) ε (RePaint's jump back).
    pub fn renoise(&self, x: Tensor<4>, noise: Tensor<4>, from: usize, to: usize) -> Tensor<4> {
        let r = self.alphas_cumprod[to] / self.alphas_cumprod[from];
        x * r.sqrt() as f32 + noise * (1.0 - r).max(0.0).sqrt() as f32
    }

    /// The v-prediction target: v = √ᾱ ε − √(1−ᾱ) x_0.
    pub fn velocity(&self, x0: Tensor<4>, noise: Tensor<4>, t: &[usize]) -> Tensor<4> {
        let (a, b) = self.coefficients(t, &x0.device());
        noise * a - x0 * b
    }

    /// x_0 and ε from x_t and a predicted v (exact inverses of the two above).
    pub fn split_v(&self, x_t: Tensor<4>, v: Tensor<4>, t: &[usize]) -> (Tensor<4>, Tensor<4>) {
        let (a, b) = self.coefficients(t, &x_t.device());
        let x0 = x_t.clone() * a.clone() - v.clone() * b.clone();
        let eps = v * a + x_t * b;
        (x0, eps)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn renoising_lands_on_the_noisier_marginal() {
        // x_from = √ᾱ_from x0 + √(1−ᾱ_from) e1, then on to `to` with e2: x0's share is
        // √ᾱ_to and the two noises' variances sum to 1 − ᾱ_to.
        let s = NoiseSchedule::salad();
        let d = Device::default();
        let one = |v: f32| Tensor::<4>::from_data(TensorData::new(vec![v], [1, 1, 1, 1]), &d);
        let scalar = |t: Tensor<4>| t.into_data().convert::<f32>().try_to_vec::<f32>().unwrap()[0] as f64;
        let (from, to) = (300, 320);
        let a = &s.alphas_cumprod;
        let x0_share = scalar(s.renoise(s.add_noise(one(1.0), one(0.0), &[from]), one(0.0), from, to));
        assert!((x0_share - a[to].sqrt()).abs() < 1e-6, "{x0_share}");
        let e1 = scalar(s.renoise(s.add_noise(one(0.0), one(1.0), &[from]), one(0.0), from, to));
        let e2 = scalar(s.renoise(one(0.0), one(1.0), from, to));
        assert!((e1 * e1 + e2 * e2 - (1.0 - a[to])).abs() < 1e-6);
    }

    #[test]
    fn closed_form_values() {
        let s = NoiseSchedule::salad();
        let beta = |t: f64| {
            let (a, b) = (0.00085f64.sqrt(), 0.012f64.sqrt());
            (a + (t - 1.0) / 999.0 * (b - a)).powi(2)
        };
        for t in [1usize, 500, 1000] {
            assert!((s.betas[t - 1] - beta(t as f64)).abs() < 1e-15, "β at t = {t}");
        }
        assert!((s.betas[0] - 0.00085).abs() < 1e-15);
        assert!((s.betas[999] - 0.012).abs() < 1e-15);
        let prod: f64 = (1..=500).map(|t| 1.0 - beta(t as f64)).product();
        assert!((s.alphas_cumprod[499] - prod).abs() < 1e-12);
        // Known values of this schedule (as in diffusers / Stable Diffusion).
        assert!((s.alphas_cumprod[0] - 0.99915).abs() < 1e-9);
        assert!((s.alphas_cumprod[999] - 0.004660).abs() < 2e-6, "{}", s.alphas_cumprod[999]);
    }

    #[test]
    fn v_prediction_inverts_noising() {
        let device = Device::default();
        let s = NoiseSchedule::salad();
        let x0 = Tensor::<4>::from_data(
            TensorData::new((0..24).map(|i| (i as f32 * 0.37).sin()).collect::<Vec<_>>(), [2, 3, 1, 4]),
            &device,
        );
        let eps = Tensor::<4>::from_data(
            TensorData::new((0..24).map(|i| (i as f32 * 1.3).cos()).collect::<Vec<_>>(), [2, 3, 1, 4]),
            &device,
        );
        let t = [10, 900];
        let xt = s.add_noise(x0.clone(), eps.clone(), &t);
        let v = s.velocity(x0.clone(), eps.clone(), &t);
        let (x0b, epsb) = s.split_v(xt, v, &t);
        let e1: f32 = (x0b - x0).abs().max().into_scalar();
        let e2: f32 = (epsb - eps).abs().max().into_scalar();
        assert!(e1 < 1e-5 && e2 < 1e-5, "{e1} {e2}");
    }
}
