//! The 263-dimensional HumanML3D motion features (`process_file` of
//! HumanML3D's `motion_representation.ipynb`) and their inverse.
//!
//! Per frame, for J = 22 joints:
//! `[root rot. velocity (1), root linear velocity xz (2), root height (1),
//!   ric positions 3(J-1), 6D rotations 6(J-1), local velocities 3J, foot contacts 4]`.

use super::kinematics::{inverse_kinematics, uniform_skeleton, Pose};
use super::quat::*;
use super::MotionError;
use crate::skeleton::Skeleton;

/// Velocity threshold (squared metres per frame) for foot contacts, as used to build HumanML3D.
pub const FEET_THRESHOLD: f64 = 0.002;

/// Slices of the feature vector, as index ranges.
#[derive(Debug, Clone, Copy)]
pub struct Layout {
    pub joints: usize,
}

impl Layout {
    pub const fn new(joints: usize) -> Self {
        Layout { joints }
    }
    pub fn dim(&self) -> usize {
        12 * self.joints - 1
    }
    pub fn root(&self) -> std::ops::Range<usize> {
        0..4
    }
    pub fn ric(&self) -> std::ops::Range<usize> {
        4..4 + 3 * (self.joints - 1)
    }
    pub fn rot(&self) -> std::ops::Range<usize> {
        let s = self.ric().end;
        s..s + 6 * (self.joints - 1)
    }
    pub fn vel(&self) -> std::ops::Range<usize> {
        let s = self.rot().end;
        s..s + 3 * self.joints
    }
    pub fn contact(&self) -> std::ops::Range<usize> {
        let s = self.vel().end;
        s..s + 4
    }
}

/// A feature sequence: `frames` rows of `dim` floats, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Features {
    pub dim: usize,
    pub data: Vec<f32>,
}

impl Features {
    pub fn frames(&self) -> usize {
        self.data.len().checked_div(self.dim).unwrap_or(0)
    }
    pub fn row(&self, t: usize) -> &[f32] {
        &self.data[t * self.dim..(t + 1) * self.dim]
    }
    pub fn row_mut(&mut self, t: usize) -> &mut [f32] {
        &mut self.data[t * self.dim..(t + 1) * self.dim]
    }
}

/// Foot contacts: a foot joint is in contact when its squared displacement to
/// the next frame is below the threshold. Returns [frame][left a, left b, right a, right b].
pub fn foot_contacts(skel: &Skeleton, p: &[Pose], threshold: f64) -> Vec<[f64; 4]> {
    p.windows(2)
        .map(|w| {
            let c = |j: usize| {
                let d = sub(w[1][j], w[0][j]);
                if dot(d, d) < threshold {
                    1.0
                } else {
                    0.0
                }
            };
            [c(skel.feet_left[0]), c(skel.feet_left[1]), c(skel.feet_right[0]), c(skel.feet_right[1])]
        })
        .collect()
}

/// Canonicalise joint positions as `process_file` does before extracting
/// features: retarget to the reference skeleton, put the lowest joint of the
/// clip on the floor, move the first root to the XZ origin, and turn the
/// clip so that its first frame faces +Z.
pub fn canonicalize(skel: &Skeleton, joints: &[Pose]) -> Vec<Pose> {
    let mut p = uniform_skeleton(skel, joints);
    let floor = p.iter().flatten().map(|v| v[1]).fold(f64::INFINITY, f64::min);
    let init = p[0][0];
    for v in p.iter_mut().flatten() {
        *v = [v[0] - init[0], v[1] - floor, v[2] - init[2]];
    }
    // Unlike the IK, this facing uses right minus left for both hips and shoulders.
    let [r_hip, l_hip, r_sdr, l_sdr] = skel.face_joints;
    let f0 = &p[0];
    let across = normalize(add(sub(f0[r_hip], f0[l_hip]), sub(f0[r_sdr], f0[l_sdr])));
    let forward = normalize(cross([0.0, 1.0, 0.0], across));
    let q = qbetween(forward, [0.0, 0.0, 1.0]);
    for v in p.iter_mut().flatten() {
        *v = qrot(q, *v);
    }
    p
}

/// HumanML3D's `process_file`: F frames of joint positions (metres, Y up)
/// to F-1 feature rows. Also returns the canonical positions.
pub fn process_file(
    skel: &Skeleton,
    joints: &[Pose],
    feet_threshold: f64,
) -> Result<(Features, Vec<Pose>), MotionError> {
    if joints.len() < 2 {
        return Err(MotionError::TooShort(joints.len()));
    }
    if joints.iter().any(|p| p.len() != skel.num_joints()) {
        return Err(MotionError::JointCount(skel.num_joints()));
    }
    if joints.iter().flatten().flatten().any(|v| !v.is_finite()) {
        return Err(MotionError::NotFinite);
    }
    let global = canonicalize(skel, joints);
    let features = extract_features(skel, &global, feet_threshold);
    if features.data.iter().any(|v| !v.is_finite()) {
        return Err(MotionError::Degenerate);
    }
    Ok((features, global))
}

/// Features of canonical positions (the second half of `process_file`).
pub fn extract_features(skel: &Skeleton, global: &[Pose], feet_threshold: f64) -> Features {
    let nj = skel.num_joints();
    let layout = Layout::new(nj);
    let contacts = foot_contacts(skel, global, feet_threshold);
    let quats = inverse_kinematics(skel, global, true);
    let r_rot: Vec<Quat> = quats.iter().map(|q| q[0]).collect();
    let n = global.len() - 1;
    let mut data = Vec::with_capacity(n * layout.dim());
    for t in 0..n {
        let (p, next) = (&global[t], &global[t + 1]);
        // Root angular velocity as the half-angle (arcsin of the delta's y), linear velocity in the next root frame.
        let dq = qmul(r_rot[t + 1], qinv(r_rot[t]));
        let vel = qrot(r_rot[t + 1], sub(next[0], p[0]));
        data.extend([dq[2].asin(), vel[0], vel[2], p[0][1]].map(|v| v as f32));
        // Rotation-invariant positions: root-relative on XZ, turned by the root rotation.
        for v in &p[1..] {
            let local = qrot(r_rot[t], [v[0] - p[0][0], v[1], v[2] - p[0][2]]);
            data.extend(local.map(|v| v as f32));
        }
        for q in &quats[t][1..] {
            data.extend(to_cont6d(*q).map(|v| v as f32));
        }
        for j in 0..nj {
            data.extend(qrot(r_rot[t], sub(next[j], p[j])).map(|v| v as f32));
        }
        data.extend(contacts[t].map(|v| v as f32));
    }
    Features { dim: layout.dim(), data }
}

/// Root rotation (about Y) and position of every frame (`recover_root_rot_pos`).
pub fn recover_root(f: &Features) -> (Vec<Quat>, Vec<Vec3>) {
    let n = f.frames();
    let mut rot = Vec::with_capacity(n);
    let mut pos = Vec::with_capacity(n);
    let (mut angle, mut xz) = (0.0f64, [0.0f64; 3]);
    for t in 0..n {
        if t > 0 {
            let prev = f.row(t - 1);
            angle += prev[0] as f64;
        }
        // Stored angles are half-angles, so [cos a, 0, sin a, 0] is the rotation.
        let q = [angle.cos(), 0.0, angle.sin(), 0.0];
        if t > 0 {
            let prev = f.row(t - 1);
            xz = add(xz, qrot(qinv(q), [prev[1] as f64, 0.0, prev[2] as f64]));
        }
        rot.push(q);
        pos.push([xz[0], f.row(t)[3] as f64, xz[2]]);
    }
    (rot, pos)
}

/// Joint positions from features (`recover_from_ric`): [frame][joint][xyz].
pub fn recover_from_ric(f: &Features, joints: usize) -> Vec<Pose> {
    let (rot, root) = recover_root(f);
    let ric = Layout::new(joints).ric();
    (0..f.frames())
        .map(|t| {
            let row = &f.row(t)[ric.clone()];
            let inv = qinv(rot[t]);
            let mut p = Vec::with_capacity(joints);
            p.push(root[t]);
            for c in row.chunks(3) {
                let v = qrot(inv, [c[0] as f64, c[1] as f64, c[2] as f64]);
                p.push([v[0] + root[t][0], v[1], v[2] + root[t][2]]);
            }
            p
        })
        .collect()
}
