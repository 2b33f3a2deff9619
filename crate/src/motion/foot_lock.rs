//! Foot lock: a post-process of generated motion that stops planted feet
//! from sliding, in two passes after Kovar et al.'s footskate cleanup (2002).
//!
//! 1. The root pass ([`lock_root`]): where the motion's own contact labels
//!    (its last 4 features, which the VAE decodes with the rest) say a foot
//!    joint is planted, the root's horizontal step is corrected by that
//!    joint's slide, so the foot stays put and the body moves over it. Only
//!    the root and local velocities change, every pose is kept.
//! 2. The leg pass ([`super::foot_plant`]): one root shift cannot hold two
//!    feet that slide apart, nor a foot that the labels call free but that
//!    drags along the floor; leg IK pins each planted foot joint.
//!
//! 3. A Gaussian of σ = `FINISH_SIGMA` frames over the position channels
//!    ([`super::smooth`]): the pins start and stop within a frame, and
//!    without it the lock raised the jerk of generated motion from 118 to
//!    171 m/s³ (real clips: 77); with it 100, foot skating 0.17 → 0.19 m/s
//!    (60 test prompts, weights of 2026-12-21; σ 0.5 gave 136, σ 1 80 and
//!    0.21 m/s; smoothing before the lock instead, σ 1: 120).
//!
//! The leg pass rewrites the positions and velocities of the features; the
//! rotations and contact labels stay as decoded. (Extracting every slice
//! anew from the positions, as for a captured clip, replaces the decoded
//! rotations and root with IK's and scored worse with the evaluator:
//! R-precision top-3 0.805 against 0.875 on 128 test prompts.)

use super::features::{recover_root, Features, Layout};
use super::foot_plant::{plant_feet, planted};
use super::kinematics::gaussian_filter1d;
use super::quat::*;
use super::recover_from_ric;
use super::smooth::smooth_features;
use crate::skeleton::Skeleton;

/// Contact label values map to lock weights linearly from `LOW` (free) to
/// `HIGH` (locked): decoded labels are soft, and a hard 0.5 threshold would
/// switch the correction on and off at flickering labels.
const LOW: f64 = 0.3;
const HIGH: f64 = 0.7;

/// Gaussian σ, in frames, of the corrections along time.
const SMOOTHING: f64 = 1.0;
/// Gaussian σ, in frames, of the last pass over the locked positions.
pub const FINISH_SIGMA: f64 = 0.75;

fn weight(label: f32) -> f64 {
    ((label as f64 - LOW) / (HIGH - LOW)).clamp(0.0, 1.0)
}

/// `f` (denormalised features of `skel`) with planted feet held in place:
/// the root pass, the leg pass, then the smoothing.
pub fn lock_feet(skel: &Skeleton, f: &Features) -> Features {
    let nj = skel.num_joints();
    let layout = Layout::new(nj);
    if f.dim != layout.dim() || f.frames() < 2 {
        return f.clone();
    }
    let rooted = lock_root(skel, f);
    let mut joints = recover_from_ric(&rooted, nj);
    let labels: Vec<[f32; 4]> = (0..rooted.frames())
        .map(|t| {
            let c = &rooted.row(t)[layout.contact()];
            [c[0], c[1], c[2], c[3]]
        })
        .collect();
    let flags = planted(skel, &joints, &labels);
    plant_feet(skel, &mut joints, &flags);
    smooth_features(&with_positions(&rooted, &joints, nj), nj, FINISH_SIGMA)
}

/// `f` with its joint positions (ric) and local velocities rewritten from
/// `joints`; its root, rotations and contact labels kept as they are.
fn with_positions(f: &Features, joints: &[Vec<Vec3>], nj: usize) -> Features {
    let layout = Layout::new(nj);
    let (rot, root) = recover_root(f);
    let mut out = f.clone();
    for t in 0..f.frames() {
        let row = out.row_mut(t);
        let ric = layout.ric();
        for j in 1..nj {
            let p = joints[t][j];
            let l = qrot(rot[t], [p[0] - root[t][0], p[1], p[2] - root[t][2]]);
            row[ric.start + 3 * (j - 1)..ric.start + 3 * j].copy_from_slice(&l.map(|v| v as f32));
        }
        if t + 1 < f.frames() {
            let vel = layout.vel();
            for j in 0..nj {
                let v = qrot(rot[t], sub(joints[t + 1][j], joints[t][j]));
                row[vel.start + 3 * j..vel.start + 3 * j + 3].copy_from_slice(&v.map(|v| v as f32));
            }
        }
    }
    out
}

/// The root pass alone: planted feet held by moving the root over them.
pub fn lock_root(skel: &Skeleton, f: &Features) -> Features {
    let nj = skel.num_joints();
    let layout = Layout::new(nj);
    if f.dim != layout.dim() || f.frames() < 2 {
        return f.clone();
    }
    let joints = recover_from_ric(f, nj);
    let (rot, _) = recover_root(f);
    let feet = skel.contact_joints;
    let (contact, vel) = (layout.contact(), layout.vel());
    // Row t−1 holds the step from frame t−1 to t (and its contact labels).
    let mut fix = vec![[0.0; 3]; f.frames()];
    for t in 1..f.frames() {
        let labels = &f.row(t - 1)[contact.clone()];
        let (mut slide, mut total, mut most) = ([0.0; 3], 0.0, 0.0f64);
        for (k, &j) in feet.iter().enumerate() {
            let w = weight(labels[k]);
            let d = sub(joints[t][j], joints[t - 1][j]);
            slide = add(slide, scale([d[0], 0.0, d[2]], w));
            total += w;
            most = most.max(w);
        }
        if total > 0.0 {
            // The planted joints' mean slide, as far as the firmest label locks.
            fix[t] = scale(slide, most / total);
        }
    }
    // A generated foot's slide is noisy from frame to frame; cancelling it
    // exactly would pass the noise to the root (jitter). Smoothed over
    // σ = 1 frame, it costs little skating (0.52 against 0.49 m/s on 40 test
    // prompts) and a quarter of the jitter (117 against 154 m/s³; raw 103).
    fix[0] = fix[1];
    let fix = gaussian_filter1d(&fix, SMOOTHING);
    let mut out = f.clone();
    for t in 1..f.frames() {
        let d = fix[t];
        if d == [0.0; 3] {
            continue;
        }
        let row = out.row_mut(t - 1);
        // The root velocity is stored in frame t's heading, local velocities in frame t−1's.
        let root = qrot(rot[t], d);
        row[1] -= root[0] as f32;
        row[2] -= root[2] as f32;
        let local = qrot(rot[t - 1], d);
        for v in row[vel.clone()].chunks_mut(3) {
            v[0] -= local[0] as f32;
            v[2] -= local[2] as f32;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::evaluation::physics::physics;
    use crate::motion::{process_file, FEET_THRESHOLD};
    use crate::HUMANML3D;

    /// The reference skeleton on the floor, turned by `yaw` and moved by `step(t)` a frame.
    fn sliding(frames: usize, yaw: f64, step: impl Fn(usize) -> [f64; 3]) -> Features {
        let offsets = HUMANML3D.target_offsets();
        let parents = HUMANML3D.parents();
        let mut rest = vec![[0.0; 3]; offsets.len()];
        for j in 0..offsets.len() {
            if let Some(p) = parents[j] {
                rest[j] = add(rest[p], offsets[j]);
            }
        }
        let low = rest.iter().map(|p| p[1]).fold(f64::INFINITY, f64::min);
        let q = [(yaw / 2.0).cos(), 0.0, (yaw / 2.0).sin(), 0.0];
        let mut at = [0.0; 3];
        let joints: Vec<_> = (0..frames)
            .map(|t| {
                at = add(at, step(t));
                rest.iter().map(|p| add(qrot(q, [p[0], p[1] - low, p[2]]), at)).collect()
            })
            .collect();
        process_file(&HUMANML3D, &joints, FEET_THRESHOLD).unwrap().0
    }

    fn contacts_to(f: &mut Features, value: f32, frames: std::ops::Range<usize>) {
        let c = Layout::new(22).contact();
        for t in frames {
            f.data[t * f.dim + c.start..t * f.dim + c.end].fill(value);
        }
    }

    #[test]
    fn both_passes_stop_a_slide_and_keep_the_body() {
        let f = sliding(30, 0.7, |_| [0.01, 0.0, 0.004]);
        let locked = lock_feet(&HUMANML3D, &f);
        assert_eq!((locked.dim, locked.frames()), (f.dim, f.frames()));
        let (p, q) = (recover_from_ric(&locked, 22), recover_from_ric(&f, 22));
        // The fixture slides at 0.22 m/s; the smoothing's edges leave mm/s.
        let (skate, raw) = (physics(&p, &HUMANML3D, 20.0).skating_m_s, physics(&q, &HUMANML3D, 20.0).skating_m_s);
        assert!(raw > 0.2 && skate < 0.01 * raw, "skating {skate} m/s against {raw}");
        // Upper body relative to the root, and the root's height: as generated.
        for t in 0..p.len() {
            for j in [3, 6, 9, 12, 15, 16, 17, 20, 21] {
                let (a, b) = (sub(p[t][j], p[t][0]), sub(q[t][j], q[t][0]));
                assert!(norm(sub(a, b)) < 1e-4, "joint {j} at frame {t}: {a:?} vs {b:?}");
            }
            assert!((p[t][0][1] - q[t][0][1]).abs() < 1e-5);
        }
    }

    #[test]
    fn a_still_motion_passes_both_passes_unchanged() {
        let f = sliding(30, 0.3, |_| [0.0; 3]);
        let locked = lock_feet(&HUMANML3D, &f);
        let worst = f.data.iter().zip(&locked.data).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
        assert!(worst < 1e-5, "features moved by {worst}");
        let rot = Layout::new(22).rot();
        assert!(
            (0..f.frames()).all(|t| f.row(t)[rot.clone()] == locked.row(t)[rot.clone()]),
            "rotations are kept as decoded"
        );
    }

    #[test]
    fn the_root_pass_stops_planted_feet_and_keeps_poses() {
        // 1 cm a frame sideways (0.2 m/s), labelled planted: a sliding body.
        let f = sliding(30, 0.7, |_| [0.01, 0.0, 0.004]);
        let skate = |f: &Features| physics(&recover_from_ric(f, 22), &HUMANML3D, 20.0).skating_m_s;
        assert!(skate(&f) > 0.15, "the fixture slides: {}", skate(&f));
        let locked = lock_root(&HUMANML3D, &f);
        assert!(skate(&locked) < 1e-4, "planted feet hold: {}", skate(&locked));
        let ric = Layout::new(22).ric();
        for t in 0..f.frames() {
            assert_eq!(f.row(t)[ric.clone()], locked.row(t)[ric.clone()], "poses unchanged at frame {t}");
        }
        // Locking again finds nothing left to correct.
        let twice = lock_root(&HUMANML3D, &locked);
        assert!(twice.data.iter().zip(&locked.data).all(|(a, b)| (a - b).abs() < 1e-5));
    }

    #[test]
    fn the_root_pass_leaves_free_feet_and_half_locks_half_labels() {
        let mut f = sliding(30, 0.0, |_| [0.01, 0.0, 0.0]);
        let n = f.frames();
        contacts_to(&mut f, 0.0, 0..n);
        assert_eq!(lock_root(&HUMANML3D, &f), f, "no contact, no change");
        // Free for the first 15 steps, then labelled half-way (0.5 → weight 0.5).
        contacts_to(&mut f, 0.5, 15..n);
        let p = recover_from_ric(&lock_root(&HUMANML3D, &f), 22);
        let speed = |t: usize| norm(sub([p[t + 1][0][0], 0.0, p[t + 1][0][2]], [p[t][0][0], 0.0, p[t][0][2]])) * 20.0;
        assert!((speed(5) - 0.2).abs() < 1e-4, "free steps keep their speed: {}", speed(5));
        assert!((speed(20) - 0.1).abs() < 1e-4, "half-locked steps slide half: {}", speed(20));
    }

    #[test]
    fn other_feature_sizes_pass_through() {
        let f = Features { dim: 251, data: vec![0.5; 251 * 3] };
        assert_eq!(lock_feet(&HUMANML3D, &f), f);
    }
}
