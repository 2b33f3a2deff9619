//! Sampling weights that lift rare sources and labels.
//!
//! The dataset is lopsided: one Bandai Namco set holds four in five training
//! clips, and its hand-raise and wave labels a third of them, while squats,
//! kicks and walking backwards have a few dozen clips each. Drawn uniformly,
//! the small model hears little of those and generates the common motions for
//! them (measured: squats, lying down and walking backwards fail even under
//! their own training captions). Draws here go source, then label, then clip:
//! a source with `n_s` clips is drawn in proportion to `n_s^(1-s)`, a label
//! with `n_l` clips within it to `n_l^(1-l)`, then its clips uniformly. So
//! `s = l = 0` is uniform over clips, `s = 1` gives every source the same
//! share, `l = 1` every label within a source the same share.

use std::collections::HashMap;

/// The two powers, as a training run records them.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Balance {
    pub source: f64,
    pub label: f64,
}

impl Balance {
    pub fn is_uniform(&self) -> bool {
        self.source == 0.0 && self.label == 0.0
    }

    /// [`balance_weights`] with these powers; a power outside [0, 1] is an error.
    pub fn weights(&self, names: &[&str], labels: &HashMap<String, String>) -> Result<Vec<f64>, BalanceError> {
        for (what, p) in [("source", self.source), ("label", self.label)] {
            if !(0.0..=1.0).contains(&p) {
                return Err(BalanceError::Power { what, value: p });
            }
        }
        Ok(balance_weights(names, labels, self.source, self.label))
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BalanceError {
    #[error("the {what} balance power {value} is outside [0, 1]")]
    Power { what: &'static str, value: f64 },
}

/// The source of a dataset clip from its name (`bn2_…`, `HDM_…`, `cmu_…`; a
/// mirrored copy's leading `M` removed; any `#start#end` crop ignored).
pub fn source_of(name: &str) -> &str {
    let base = name.split('#').next().unwrap_or(name);
    let base = base.strip_prefix('M').unwrap_or(base);
    base.split('_').next().unwrap_or(base)
}

/// Weights for the clips `names`, with their content labels from `labels`
/// (`labels.tsv`; a clip without one counts in an unlabelled group of its
/// source). They sum to 1.
pub fn balance_weights(
    names: &[&str],
    labels: &HashMap<String, String>,
    source_power: f64,
    label_power: f64,
) -> Vec<f64> {
    let label = |n: &str| labels.get(n.split('#').next().unwrap_or(n)).map_or("", String::as_str);
    let mut sources: HashMap<&str, usize> = HashMap::new();
    let mut groups: HashMap<(&str, &str), usize> = HashMap::new();
    for &n in names {
        *sources.entry(source_of(n)).or_default() += 1;
        *groups.entry((source_of(n), label(n))).or_default() += 1;
    }
    let source_mass = |n: usize| (n as f64).powf(1.0 - source_power);
    let label_mass = |n: usize| (n as f64).powf(1.0 - label_power);
    let total: f64 = sources.values().map(|&n| source_mass(n)).sum();
    let mut label_totals: HashMap<&str, f64> = HashMap::new();
    for (&(s, _), &n) in &groups {
        *label_totals.entry(s).or_default() += label_mass(n);
    }
    names
        .iter()
        .map(|&n| {
            let (s, g) = (source_of(n), groups[&(source_of(n), label(n))]);
            source_mass(sources[s]) / total * label_mass(g) / label_totals[s] / g as f64
        })
        .collect()
}

/// Running sums of non-negative weights.
pub(crate) fn running_sums(w: impl Iterator<Item = f64>) -> Vec<f64> {
    w.scan(0.0, |acc, x| {
        *acc += x.max(0.0);
        Some(*acc)
    })
    .collect()
}

/// The index drawn by a uniform point `u` in [0, 1) over running sums.
pub(crate) fn first_past(sums: &[f64], u: f64) -> usize {
    let r = u * sums.last().copied().unwrap_or(0.0);
    sums.partition_point(|&s| s <= r).min(sums.len().saturating_sub(1))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sources_come_from_names_mirrored_or_cropped() {
        assert_eq!(source_of("bn2_walk_normal_001"), "bn2");
        assert_eq!(source_of("MHDM_mm_squat1Reps_037_120"), "HDM");
        assert_eq!(source_of("cmu_06_06#10#80"), "cmu");
    }

    #[test]
    fn full_powers_give_every_source_and_label_the_same_share() {
        let labels: HashMap<String, String> =
            [("a_1", "x"), ("a_2", "x"), ("a_3", "y"), ("b_1", "z")].map(|(k, v)| (k.into(), v.into())).into();
        let names = ["a_1", "a_2", "a_3", "b_1", "b_2"];
        let share = |w: &[f64], pick: &[usize]| pick.iter().map(|&i| w[i]).sum::<f64>() / w.iter().sum::<f64>();
        let uniform = balance_weights(&names, &labels, 0.0, 0.0);
        assert!(uniform.iter().all(|&w| (w - 0.2).abs() < 1e-12), "{uniform:?}");
        let w = balance_weights(&names, &labels, 1.0, 1.0);
        // Sources a and b half each; within a, labels x and y a quarter each;
        // within b, label z and the unlabelled b_2 a quarter each.
        assert!((share(&w, &[0, 1, 2]) - 0.5).abs() < 1e-12);
        assert!((share(&w, &[0, 1]) - 0.25).abs() < 1e-12);
        assert!((share(&w, &[2]) - 0.25).abs() < 1e-12);
        assert!((share(&w, &[4]) - 0.25).abs() < 1e-12);
        assert!(Balance { source: 1.5, label: 0.0 }.weights(&names, &labels).unwrap_err().to_string().contains("1.5"));
        let half = balance_weights(&names, &labels, 0.5, 0.5);
        assert!(share(&half, &[2]) > share(&uniform, &[2]) && share(&half, &[2]) < 0.25);
    }
}
