//! Z-normalisation of features with a dataset's Mean/Std.

use super::features::Features;
use super::MotionError;

#[derive(Debug, Clone, PartialEq)]
pub struct Normalizer {
    pub mean: Vec<f32>,
    pub std: Vec<f32>,
}

impl Normalizer {
    pub fn new(mean: Vec<f32>, std: Vec<f32>) -> Result<Self, MotionError> {
        if mean.len() != std.len() {
            return Err(MotionError::StatsLength { mean: mean.len(), std: std.len() });
        }
        if let Some(index) = std.iter().position(|s| !(s.is_finite() && *s > 0.0)) {
            return Err(MotionError::Std { index, value: std[index] });
        }
        if mean.iter().any(|m| !m.is_finite()) {
            return Err(MotionError::Mean);
        }
        Ok(Normalizer { mean, std })
    }

    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    pub fn normalize(&self, f: &Features) -> Features {
        self.map(f, |v, m, s| (v - m) / s)
    }

    pub fn denormalize(&self, f: &Features) -> Features {
        self.map(f, |v, m, s| v * s + m)
    }

    fn map(&self, f: &Features, op: impl Fn(f32, f32, f32) -> f32) -> Features {
        assert_eq!(f.dim, self.dim(), "feature dimension differs from the normalizer's");
        let data = f
            .data
            .iter()
            .enumerate()
            .map(|(i, &v)| {
                let k = i % f.dim;
                op(v, self.mean[k], self.std[k])
            })
            .collect();
        Features { dim: f.dim, data }
    }

    /// Statistics over many clips, HumanML3D-style (`cal_mean_variance.ipynb`):
    /// per-channel mean; each feature group's std replaced by its average over
    /// the group, so a group keeps its internal proportions.
    pub fn fit(clips: &[&Features], joints: usize) -> Result<Self, MotionError> {
        let dim = clips.first().ok_or(MotionError::NoClips)?.dim;
        let (mut sum, mut sq, mut n) = (vec![0f64; dim], vec![0f64; dim], 0usize);
        for f in clips {
            for t in 0..f.frames() {
                for (k, &v) in f.row(t).iter().enumerate() {
                    sum[k] += v as f64;
                    sq[k] += (v as f64) * (v as f64);
                }
                n += 1;
            }
        }
        let mean: Vec<f64> = sum.iter().map(|s| s / n as f64).collect();
        let mut std: Vec<f64> = sq.iter().zip(&mean).map(|(q, m)| (q / n as f64 - m * m).max(0.0).sqrt()).collect();
        let l = super::features::Layout::new(joints);
        for r in [0..1, 1..3, 3..4, l.ric(), l.rot(), l.vel(), l.contact()] {
            let m = std[r.clone()].iter().sum::<f64>() / r.len() as f64;
            std[r].fill(m);
        }
        // A constant channel (contacts never change in a tiny set) would divide by zero.
        let std = std.iter().map(|s| if *s > 1e-6 { *s as f32 } else { 1.0 }).collect();
        Normalizer::new(mean.iter().map(|m| *m as f32).collect(), std)
    }
}
