//! DDIM sampling (η = 0), with diffusers' defaults as SALAD uses them:
//! "leading" timestep spacing, no offset, final ᾱ = 1, v-prediction.

use super::schedule::NoiseSchedule;
use burn::tensor::Tensor;

/// A step count the schedule cannot be sampled with.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("steps must be between 1 and {max}, got {steps}")]
pub struct StepsError {
    pub steps: usize,
    pub max: usize,
}

#[derive(Debug, Clone)]
pub struct Ddim {
    pub schedule: NoiseSchedule,
    /// Timesteps visited, from noisiest to cleanest.
    pub timesteps: Vec<usize>,
}

impl Ddim {
    /// `steps` inference steps; any count from 1 to the schedule's length.
    pub fn new(schedule: NoiseSchedule, steps: usize) -> Result<Self, StepsError> {
        let n = schedule.num_steps();
        if steps == 0 || steps > n {
            return Err(StepsError { steps, max: n });
        }
        let ratio = n / steps;
        let timesteps = (0..steps).rev().map(|i| i * ratio).collect();
        Ok(Ddim { schedule, timesteps })
    }

    /// The timestep the sampler lands on after `t`, or None past the last one.
    pub fn prev(&self, t: usize) -> Option<usize> {
        let ratio = self.schedule.num_steps() / self.timesteps.len();
        t.checked_sub(ratio)
    }

    /// The timesteps of DDIM inversion: the sampler's, cleanest first.
    pub fn inversion_timesteps(&self) -> Vec<usize> {
        self.timesteps.iter().rev().copied().collect()
    }

    /// One step of DDIM inversion (diffusers' `DDIMInverseScheduler`): from
    /// `x` at the noise level of timestep `from` (None: clean, ᾱ = 1) up to
    /// timestep `t`, with the network's v prediction for `x` at `t`. `x` is
    /// split into its clean part and its noise at its own level, and the two
    /// are mixed again at `t`'s: the sampler's step run backwards.
    pub fn invert_step(&self, v: Tensor<4>, from: Option<usize>, t: usize, x: Tensor<4>) -> Tensor<4> {
        let a = from.map(|f| self.schedule.alphas_cumprod[f]).unwrap_or(1.0);
        let (sa, sb) = (a.sqrt() as f32, (1.0 - a).sqrt() as f32);
        let x0 = x.clone() * sa - v.clone() * sb;
        let eps = v * sa + x * sb;
        let next = self.schedule.alphas_cumprod[t];
        x0 * next.sqrt() as f32 + eps * (1.0 - next).sqrt() as f32
    }

    /// One DDIM step from x_t with the network's v prediction.
    pub fn step(&self, v: Tensor<4>, t: usize, x_t: Tensor<4>) -> Tensor<4> {
        let b = x_t.dims()[0];
        let (x0, eps) = self.schedule.split_v(x_t, v, &vec![t; b]);
        let a_prev = self.prev(t).map(|p| self.schedule.alphas_cumprod[p]).unwrap_or(1.0);
        x0 * a_prev.sqrt() as f32 + eps * (1.0 - a_prev).sqrt() as f32
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::{Device, TensorData};

    #[test]
    fn leading_spacing() {
        let d = Ddim::new(NoiseSchedule::salad(), 50).unwrap();
        assert_eq!(d.timesteps.len(), 50);
        assert_eq!(d.timesteps[0], 980);
        assert_eq!(d.timesteps[1], 960);
        assert_eq!(*d.timesteps.last().unwrap(), 0);
        let d = Ddim::new(NoiseSchedule::salad(), 7).unwrap();
        assert_eq!(d.timesteps, vec![852, 710, 568, 426, 284, 142, 0]);
        assert!(Ddim::new(NoiseSchedule::salad(), 0).is_err());
        assert!(Ddim::new(NoiseSchedule::salad(), 1001).is_err());
    }

    #[test]
    fn inversion_with_the_exact_prediction_reaches_the_noised_sample() {
        // Given at each level the true v of x0 and eps there, inversion lands on
        // x0 noised to the first sampling timestep, and sampling goes back to x0.
        let device = Device::default();
        let s = NoiseSchedule::salad();
        let x0 = Tensor::<4>::from_data(TensorData::new(vec![0.3f32, -1.2, 0.8, 2.0], [1, 2, 1, 2]), &device);
        let eps = Tensor::<4>::from_data(TensorData::new(vec![1.0f32, 0.5, -0.7, 0.1], [1, 2, 1, 2]), &device);
        let d = Ddim::new(s.clone(), 10).unwrap();
        let ts = d.inversion_timesteps();
        assert_eq!((ts[0], *ts.last().unwrap()), (0, d.timesteps[0]));
        let (mut x, mut from) = (x0.clone(), None::<usize>);
        for &t in &ts {
            let v = match from {
                None => eps.clone(), // at ᾱ = 1 the velocity is the noise
                Some(f) => s.velocity(x0.clone(), eps.clone(), &[f]),
            };
            x = d.invert_step(v, from, t, x);
            from = Some(t);
        }
        let noised = s.add_noise(x0.clone(), eps.clone(), &[d.timesteps[0]]);
        let err: f32 = (x.clone() - noised).abs().max().into_scalar();
        assert!(err < 1e-5, "inverted {err}");
        for &t in &d.timesteps {
            x = d.step(s.velocity(x0.clone(), eps.clone(), &[t]), t, x);
        }
        let err: f32 = (x - x0).abs().max().into_scalar();
        assert!(err < 1e-4, "round trip {err}");
    }

    #[test]
    fn exact_prediction_reaches_the_sample() {
        // With the true v at every step, DDIM lands on x_0 exactly.
        let device = Device::default();
        let s = NoiseSchedule::salad();
        let x0 = Tensor::<4>::from_data(TensorData::new(vec![0.3f32, -1.2, 0.8, 2.0], [1, 2, 1, 2]), &device);
        let eps = Tensor::<4>::from_data(TensorData::new(vec![1.0f32, 0.5, -0.7, 0.1], [1, 2, 1, 2]), &device);
        let d = Ddim::new(s.clone(), 10).unwrap();
        let mut x = s.add_noise(x0.clone(), eps.clone(), &[d.timesteps[0]]);
        for &t in &d.timesteps {
            let v = s.velocity(x0.clone(), eps.clone(), &[t]);
            x = d.step(v, t, x);
        }
        let err: f32 = (x - x0).abs().max().into_scalar();
        assert!(err < 1e-4, "{err}");
    }
}
