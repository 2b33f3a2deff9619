//! The text-to-motion metrics of Guo et al. (2022), as the paper's tables
//! report them, over evaluator codes (rows of equal length, host side):
//! R-precision in batches of 32, FID, MM-Dist, Diversity and MultiModality.

use nalgebra::{DMatrix, DVector, SymmetricEigen};
use rand::rngs::ChaCha8Rng;
use rand::seq::SliceRandom;
use rand::{RngExt, SeedableRng};

pub type Codes = [Vec<f32>];

fn dist(a: &[f32], b: &[f32]) -> f64 {
    a.iter().zip(b).map(|(x, y)| ((x - y) as f64).powi(2)).sum::<f64>().sqrt()
}

/// Top-1..k retrieval accuracy of each motion's own text among the texts of
/// its batch (`batch` motions, shuffled by `seed`; a last partial batch is
/// dropped, as the official evaluation does). Euclidean distance.
pub fn r_precision(motion: &Codes, text: &Codes, batch: usize, k: usize, seed: u64) -> Vec<f64> {
    assert_eq!(motion.len(), text.len());
    let mut order: Vec<usize> = (0..motion.len()).collect();
    order.shuffle(&mut ChaCha8Rng::seed_from_u64(seed));
    let mut hits = vec![0usize; k];
    let mut n = 0;
    for group in order.chunks_exact(batch) {
        for &i in group {
            let own = dist(&motion[i], &text[i]);
            let rank = group.iter().filter(|&&j| j != i && dist(&motion[i], &text[j]) < own).count();
            for (r, h) in hits.iter_mut().enumerate() {
                *h += usize::from(rank <= r);
            }
            n += 1;
        }
    }
    hits.iter().map(|&h| h as f64 / n.max(1) as f64).collect()
}

/// Mean distance between each motion and its own text.
pub fn mm_dist(motion: &Codes, text: &Codes) -> f64 {
    motion.iter().zip(text).map(|(m, t)| dist(m, t)).sum::<f64>() / motion.len().max(1) as f64
}

/// Mean distance between `pairs` random pairs of codes (300 in the paper).
pub fn diversity(codes: &Codes, pairs: usize, seed: u64) -> f64 {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = codes.len();
    if n < 2 {
        return 0.0;
    }
    let total: f64 = (0..pairs)
        .map(|_| {
            let i = rng.random_range(0..n);
            let j = (i + rng.random_range(1..n)) % n;
            dist(&codes[i], &codes[j])
        })
        .sum();
    total / pairs.max(1) as f64
}

/// Mean distance between pairs of motions generated for the same prompt:
/// `groups[p]` holds the codes of prompt p's motions (10 pairs each in the paper).
pub fn multimodality(groups: &[Vec<Vec<f32>>], pairs: usize, seed: u64) -> f64 {
    let per: Vec<f64> = groups
        .iter()
        .enumerate()
        .filter(|(_, g)| g.len() >= 2)
        .map(|(p, g)| diversity(g, pairs, seed + p as u64))
        .collect();
    per.iter().sum::<f64>() / per.len().max(1) as f64
}

fn moments(codes: &Codes) -> (DVector<f64>, DMatrix<f64>) {
    let (n, d) = (codes.len(), codes[0].len());
    let x = DMatrix::from_fn(n, d, |i, j| codes[i][j] as f64);
    let mu = DVector::from_fn(d, |j, _| x.column(j).mean());
    let centred = DMatrix::from_fn(n, d, |i, j| x[(i, j)] - mu[j]);
    let cov = centred.transpose() * &centred / (n as f64 - 1.0).max(1.0);
    (mu, cov)
}

/// Square root of a symmetric positive semi-definite matrix (negative
/// eigenvalues from rounding clamp to 0).
fn sqrt_psd(m: &DMatrix<f64>) -> DMatrix<f64> {
    let e = SymmetricEigen::new((m + m.transpose()) / 2.0);
    let s = DMatrix::from_diagonal(&e.eigenvalues.map(|v| v.max(0.0).sqrt()));
    &e.eigenvectors * s * e.eigenvectors.transpose()
}

/// Fréchet distance between Gaussians fitted to two sets of codes:
/// |μ₁−μ₂|² + Tr(Σ₁ + Σ₂ − 2 (Σ₁Σ₂)^½), with Tr((Σ₁Σ₂)^½) computed as
/// Tr((Σ₁^½ Σ₂ Σ₁^½)^½), which is symmetric.
pub fn fid(a: &Codes, b: &Codes) -> Result<f64, super::EvalError> {
    if a.len() < 2 || b.len() < 2 || a[0].len() != b[0].len() {
        let m = format!("FID needs two sets of at least 2 codes of one size, got {} and {}", a.len(), b.len());
        return Err(super::EvalError::TooFew(m));
    }
    let ((m1, s1), (m2, s2)) = (moments(a), moments(b));
    let r1 = sqrt_psd(&s1);
    let cross = sqrt_psd(&(&r1 * &s2 * &r1)).trace();
    Ok(((m1 - m2).norm_squared() + s1.trace() + s2.trace() - 2.0 * cross).max(0.0))
}

/// Mean and 95 % interval half-width (1.96 σ / √n) of repeated measurements.
pub fn mean_interval(x: &[f64]) -> (f64, f64) {
    let n = x.len() as f64;
    let mean = x.iter().sum::<f64>() / n.max(1.0);
    if x.len() < 2 {
        return (mean, 0.0);
    }
    let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, 1.96 * (var / n).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_distr::{Distribution, StandardNormal};

    fn gaussian(n: usize, d: usize, shift: f32, scale: f32, seed: u64) -> Vec<Vec<f32>> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| {
                (0..d)
                    .map(|_| {
                        let z: f64 = StandardNormal.sample(&mut rng);
                        shift + scale * z as f32
                    })
                    .collect()
            })
            .collect()
    }

    #[test]
    fn fid_matches_the_closed_form() {
        let a = gaussian(4000, 4, 0.0, 1.0, 1);
        assert!(fid(&a, &a).unwrap() < 1e-9, "a set against itself");
        // N(0, I) vs N(1, 4 I) in 4-D: 4·1² + 4·(1 + 4 − 2·2) = 8.
        let b = gaussian(4000, 4, 1.0, 2.0, 2);
        let f = fid(&a, &b).unwrap();
        assert!((f - 8.0).abs() < 0.5, "{f}");
        assert!(fid(&a[..1], &b).is_err());
    }

    #[test]
    fn r_precision_mm_dist_diversity() {
        // Texts equal to their motions: every motion retrieves its own text first.
        let m = gaussian(64, 8, 0.0, 1.0, 3);
        let p = r_precision(&m, &m, 32, 3, 0);
        assert_eq!(p, vec![1.0, 1.0, 1.0]);
        assert_eq!(mm_dist(&m, &m), 0.0);
        // Unrelated texts: chance is about 1/32 at top 1.
        let t = gaussian(64 * 40, 8, 0.0, 1.0, 4);
        let m = gaussian(64 * 40, 8, 0.0, 1.0, 5);
        let p = r_precision(&m, &t, 32, 3, 0);
        assert!(p[0] < 0.06 && p[0] <= p[1] && p[1] <= p[2], "{p:?}");
        // E|x − y| for x, y ~ N(0, I₈) is about √(2·8) = 4.
        let d = diversity(&m, 300, 0);
        assert!((d - 4.0).abs() < 0.4, "{d}");
        assert_eq!(diversity(&m[..1], 300, 0), 0.0);
        let same = vec![vec![vec![1.0, 2.0]; 3]; 2];
        assert_eq!(multimodality(&same, 10, 0), 0.0);
    }

    #[test]
    fn interval_of_repeats() {
        let (m, h) = mean_interval(&[1.0, 2.0, 3.0]);
        assert!((m - 2.0).abs() < 1e-12 && (h - 1.96 / 3f64.sqrt()).abs() < 1e-12);
        assert_eq!(mean_interval(&[5.0]), (5.0, 0.0));
    }
}
