//! HumanML3D's chain-wise inverse and forward kinematics (`common/skeleton.py`).
//!
//! Each chain starts from the root rotation again, so a joint's local
//! rotation is relative to its chain, not to its tree parent. IK and FK agree
//! on this, which is all the features need.

use super::quat::*;
use crate::skeleton::Skeleton;

/// One pose: a position per joint.
pub type Pose = Vec<Vec3>;

/// Offsets of a skeleton measured from one pose: |bone| × rest direction.
pub fn offsets_from_pose(skel: &Skeleton, pose: &[Vec3]) -> Vec<Vec3> {
    let parents = skel.parents();
    (0..skel.num_joints())
        .map(|j| match parents[j] {
            None => skel.raw_offsets[j],
            Some(p) => scale(skel.raw_offsets[j], norm(sub(pose[j], pose[p]))),
        })
        .collect()
}

/// Facing direction of every frame: the horizontal normal of the hips and
/// shoulders, as HumanML3D computes it.
///
/// `Skeleton.inverse_kinematics_np` unpacks `face_joint_idx = [r_hip, l_hip,
/// r_sdr, l_sdr]` as `l_hip, r_hip, sdr_r, sdr_l`, so its hip term has the
/// opposite sign of its shoulder term; shoulders are wider than hips, so the
/// sum still points to the right. The features of the dataset (and its
/// Mean/Std) carry this quirk, so it is kept here on purpose.
pub fn ik_forward_dirs(skel: &Skeleton, joints: &[Pose]) -> Vec<Vec3> {
    let [a, b, c, d] = skel.face_joints;
    joints
        .iter()
        .map(|p| {
            let across = add(sub(p[b], p[a]), sub(p[c], p[d]));
            cross([0.0, 1.0, 0.0], normalize(across))
        })
        .collect()
}

/// scipy's Gaussian kernel of `gaussian_filter1d`: its radius and normalised weights.
pub fn gaussian_kernel(sigma: f64) -> (isize, Vec<f64>) {
    let radius = (4.0 * sigma + 0.5) as isize;
    let mut w: Vec<f64> = (-radius..=radius).map(|i| (-0.5 * (i as f64 / sigma).powi(2)).exp()).collect();
    let s: f64 = w.iter().sum();
    w.iter_mut().for_each(|v| *v /= s);
    (radius, w)
}

/// scipy's `gaussian_filter1d(x, sigma, mode='nearest')` along time, per channel.
pub fn gaussian_filter1d(x: &[Vec3], sigma: f64) -> Vec<Vec3> {
    let (radius, w) = gaussian_kernel(sigma);
    let n = x.len() as isize;
    (0..n)
        .map(|t| {
            let mut acc = [0.0; 3];
            for (k, wk) in w.iter().enumerate() {
                let i = (t + k as isize - radius).clamp(0, n - 1) as usize;
                acc = add(acc, scale(x[i], *wk));
            }
            acc
        })
        .collect()
}

/// Local joint rotations [frame][joint] (root rotation at joint 0) that take
/// the raw offsets to the pose's bone directions.
///
/// As in the official code, the root rotation of the first frame is set to
/// the identity, and with `smooth_forward` the facing direction is smoothed
/// with a Gaussian of σ = 20 frames first.
pub fn inverse_kinematics(skel: &Skeleton, joints: &[Pose], smooth_forward: bool) -> Vec<Vec<Quat>> {
    let mut forward = ik_forward_dirs(skel, joints);
    if smooth_forward {
        forward = gaussian_filter1d(&forward, 20.0);
    }
    let target = [0.0, 0.0, 1.0];
    let mut root: Vec<Quat> = forward.iter().map(|f| qbetween(normalize(*f), target)).collect();
    if let Some(r) = root.first_mut() {
        *r = IDENTITY;
    }
    let nj = skel.num_joints();
    joints
        .iter()
        .zip(&root)
        .map(|(p, &rq)| {
            let mut q = vec![IDENTITY; nj];
            q[0] = rq;
            for chain in skel.chains {
                let mut r = rq;
                for w in chain.windows(2) {
                    let u = skel.raw_offsets[w[1]];
                    let v = normalize(sub(p[w[1]], p[w[0]]));
                    let local = qmul(qinv(r), qbetween(u, v));
                    q[w[1]] = local;
                    r = qmul(r, local);
                }
            }
            q
        })
        .collect()
}

/// Joint positions from local rotations, root positions and bone offsets.
pub fn forward_kinematics(skel: &Skeleton, rotations: &[Vec<Quat>], root: &[Vec3], offsets: &[Vec3]) -> Vec<Pose> {
    rotations
        .iter()
        .zip(root)
        .map(|(q, &r0)| {
            let mut p = vec![[0.0; 3]; skel.num_joints()];
            p[0] = r0;
            for chain in skel.chains {
                let mut r = q[0];
                for w in chain.windows(2) {
                    r = qmul(r, q[w[1]]);
                    p[w[1]] = add(qrot(r, offsets[w[1]]), p[w[0]]);
                }
            }
            p
        })
        .collect()
}

/// Retarget a motion to the skeleton's reference bone lengths
/// (`uniform_skeleton`): IK on the source, FK with the target offsets, root
/// path scaled by the ratio of leg lengths.
pub fn uniform_skeleton(skel: &Skeleton, joints: &[Pose]) -> Vec<Pose> {
    let src = offsets_from_pose(skel, &joints[0]);
    let tgt = skel.target_offsets();
    let leg =
        |o: &[Vec3]| -> f64 { skel.leg_joints.iter().map(|&j| o[j].iter().fold(0.0f64, |m, v| m.max(v.abs()))).sum() };
    let ratio = leg(&tgt) / leg(&src);
    let root: Vec<Vec3> = joints.iter().map(|p| scale(p[0], ratio)).collect();
    let rot = inverse_kinematics(skel, joints, false);
    forward_kinematics(skel, &rot, &root, &tgt)
}

/// Mirror a motion left-right: negate x and swap counterpart joints.
pub fn mirror(skel: &Skeleton, joints: &[Pose]) -> Vec<Pose> {
    joints.iter().map(|p| skel.mirror.iter().map(|&m| [-p[m][0], p[m][1], p[m][2]]).collect()).collect()
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::skeleton::HUMANML3D;

    /// A rest pose of the reference skeleton turned by `yaw`.
    pub(crate) fn rest_pose(yaw: f64) -> Pose {
        let s = &HUMANML3D;
        let off = s.target_offsets();
        let mut p = vec![[0.0; 3]; 22];
        p[0] = [0.0, 0.95, 0.0];
        for chain in s.chains {
            for w in chain.windows(2) {
                p[w[1]] = add(p[w[0]], qrot(qyaw(yaw), off[w[1]]));
            }
        }
        p
    }

    #[test]
    fn ik_then_fk_reproduces_positions() {
        let s = &HUMANML3D;
        // A bent pose: perturb directions, keep lengths.
        let mut frames = vec![];
        for t in 0..5 {
            let mut p = rest_pose(0.3 * t as f64);
            p[18] = add(p[16], [0.1, -0.2, 0.1 * t as f64]);
            frames.push(p);
        }
        let offsets = offsets_from_pose(s, &frames[0]);
        let rot = inverse_kinematics(s, &frames, false);
        let root: Vec<Vec3> = frames.iter().map(|p| p[0]).collect();
        let back = forward_kinematics(s, &rot, &root, &offsets);
        for (a, b) in frames.iter().zip(&back) {
            // Bone directions are reproduced; joints after 18 keep their lengths from frame 0.
            for j in [1, 4, 7, 10, 15, 16, 13] {
                assert!(norm(sub(a[j], b[j])) < 1e-9, "joint {j}");
            }
            let d1 = normalize(sub(a[18], a[16]));
            let d2 = normalize(sub(b[18], b[16]));
            assert!(norm(sub(d1, d2)) < 1e-9);
        }
    }

    #[test]
    fn gaussian_filter_keeps_constants_and_smooths() {
        let x: Vec<Vec3> = (0..50).map(|i| [1.0, if i == 25 { 10.0 } else { 0.0 }, 0.0]).collect();
        let y = gaussian_filter1d(&x, 20.0);
        assert!(y.iter().all(|v| (v[0] - 1.0).abs() < 1e-12));
        let peak = y[25][1];
        assert!(peak < 0.3 && peak > 0.1, "{peak}");
    }
}
