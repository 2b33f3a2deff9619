//! The learning rate of every run: linear warm-up, then step decays.

/// `lr · (step + 1) / warmup_steps` during warm-up, then `lr · gammaᵏ` once
/// `k` of the `milestones` (fractions of `max_steps`) are passed.
#[derive(Debug, Clone, PartialEq)]
pub struct LrSchedule {
    pub lr: f64,
    pub warmup_steps: usize,
    pub milestones: Vec<f64>,
    pub gamma: f64,
    pub max_steps: usize,
}

impl LrSchedule {
    /// The rate of (0-based) step `step`.
    pub fn at(&self, step: usize) -> f64 {
        if step < self.warmup_steps {
            return self.lr * (step + 1) as f64 / self.warmup_steps as f64;
        }
        let passed = self.milestones.iter().filter(|&&m| step as f64 >= m * self.max_steps as f64).count();
        self.lr * self.gamma.powi(passed as i32)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn warms_up_then_decays_at_each_milestone() {
        let s = LrSchedule { lr: 1.0, warmup_steps: 4, milestones: vec![0.5, 0.75], gamma: 0.1, max_steps: 100 };
        let at: Vec<f64> = [0, 3, 4, 49, 50, 74, 75, 99].iter().map(|&k| s.at(k)).collect();
        let want = [0.25, 1.0, 1.0, 1.0, 0.1, 0.1, 0.01, 0.01];
        for (a, w) in at.iter().zip(want) {
            assert!((a - w).abs() < 1e-12, "{at:?}");
        }
        let flat = LrSchedule { milestones: vec![], warmup_steps: 0, ..s };
        assert_eq!(flat.at(99), 1.0);
    }
}
