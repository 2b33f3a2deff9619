//! Temporal smoothing of features: a Gaussian over frames of every channel
//! that the joint positions are made from (root velocities and height, ric
//! positions, local velocities), the 6D rotations and the contact labels kept
//! as they are. The foot lock ends with it: its pins start and stop within a
//! frame, which the jerk (the jitter metric) sees as frame-to-frame noise.

use super::features::{Features, Layout};
use super::kinematics::gaussian_kernel;

/// `f` with its position channels convolved over time with a Gaussian of
/// `sigma` frames (scipy's `gaussian_filter1d`, edges repeating the first and
/// last frame). `sigma <= 0`, or a layout that is not `joints`', leaves `f` as it is.
pub fn smooth_features(f: &Features, joints: usize, sigma: f64) -> Features {
    let layout = Layout::new(joints);
    let n = f.frames();
    if sigma <= 0.0 || f.dim != layout.dim() || n < 2 {
        return f.clone();
    }
    let (radius, weights) = gaussian_kernel(sigma);
    let channels = layout.root().chain(layout.ric()).chain(layout.vel());
    let mut out = f.clone();
    for c in channels {
        for t in 0..n as isize {
            let mut acc = 0.0;
            for (w, k) in weights.iter().zip(-radius..=radius) {
                let s = (t + k).clamp(0, n as isize - 1) as usize;
                acc += w * f.data[s * f.dim + c] as f64;
            }
            out.data[t as usize * f.dim + c] = acc as f32;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn features(frames: usize, value: impl Fn(usize, usize) -> f32) -> Features {
        let dim = Layout::new(22).dim();
        Features { dim, data: (0..frames * dim).map(|i| value(i / dim, i % dim)).collect() }
    }

    #[test]
    fn a_constant_and_a_line_pass_unchanged() {
        let f = features(30, |_, c| c as f32);
        assert_eq!(smooth_features(&f, 22, 1.0), f);
        // A line is kept away from the edges (the edges repeat the end frames).
        let f = features(30, |t, _| t as f32 * 0.1);
        let s = smooth_features(&f, 22, 1.0);
        for t in 4..26 {
            assert!((s.row(t)[5] - f.row(t)[5]).abs() < 1e-5, "frame {t}");
        }
    }

    #[test]
    fn frame_to_frame_noise_is_damped_and_rotations_and_contacts_kept() {
        let layout = Layout::new(22);
        let f = features(40, |t, _| if t % 2 == 0 { 1.0 } else { -1.0 });
        let s = smooth_features(&f, 22, 1.0);
        let c = layout.ric().start;
        assert!(s.row(20)[c].abs() < 0.05, "alternating ±1 after σ = 1: {}", s.row(20)[c]);
        assert_eq!(s.row(20)[layout.rot().start], f.row(20)[layout.rot().start]);
        assert_eq!(s.row(20)[layout.contact().start], f.row(20)[layout.contact().start]);
    }

    #[test]
    fn no_sigma_or_another_layout_is_left_alone() {
        let f = features(10, |t, c| (t * c) as f32);
        assert_eq!(smooth_features(&f, 22, 0.0), f);
        let other = Features { dim: 7, data: vec![1.0; 70] };
        assert_eq!(smooth_features(&other, 22, 1.0), other);
    }
}
