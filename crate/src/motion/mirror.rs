//! The exact left-right mirror of a motion in HumanML3D features: the
//! features of the reflected joints (x negated, left and right joints
//! swapped), computed from the features themselves, so a motion keeps its
//! length. The reference skeleton's rest offsets are mirror-symmetric, so a
//! joint's mirrored rotation is its partner's `M R M` with M = diag(−1, 1, 1).

use super::features::{Features, Layout};
use crate::skeleton::Skeleton;

/// Sign of each 6D entry (`[m00, m10, m20, m01, m11, m21]`) under `M R M`.
const ROT6_SIGNS: [f32; 6] = [1.0, -1.0, -1.0, -1.0, 1.0, 1.0];

/// The mirror of RAW (not normalised) features of `skel`.
pub fn mirror_features(skel: &Skeleton, f: &Features) -> Features {
    let nj = skel.num_joints();
    let l = Layout::new(nj);
    let mut out = f.clone();
    for t in 0..f.frames() {
        let (src, dst) = (f.row(t), out.row_mut(t));
        // Yaw velocity and sideways velocity change sign; height does not.
        dst[0] = -src[0];
        dst[1] = -src[1];
        for j in 0..nj {
            let m = skel.mirror[j];
            for k in 0..3 {
                let s = if k == 0 { -1.0 } else { 1.0 };
                dst[l.vel().start + 3 * j + k] = s * src[l.vel().start + 3 * m + k];
                if j > 0 {
                    dst[l.ric().start + 3 * (j - 1) + k] = s * src[l.ric().start + 3 * (m - 1) + k];
                }
            }
            if j > 0 {
                for k in 0..6 {
                    dst[l.rot().start + 6 * (j - 1) + k] = ROT6_SIGNS[k] * src[l.rot().start + 6 * (m - 1) + k];
                }
            }
        }
        // Contacts: [left ankle, left foot, right ankle, right foot].
        let c = l.contact().start;
        for k in 0..2 {
            dst[c + k] = src[c + 2 + k];
            dst[c + 2 + k] = src[c + k];
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motion::features::{process_file, recover_from_ric, FEET_THRESHOLD};
    use crate::motion::kinematics::mirror;
    use crate::motion::Pose;
    use crate::HUMANML3D;

    /// A walk-like motion: the root moves forward and turns, the right wrist rises, the left knee bends.
    fn motion() -> Vec<Pose> {
        let rest = crate::motion::kinematics::tests::rest_pose(0.0);
        (0..30)
            .map(|t| {
                let s = t as f64 / 29.0;
                let (c, sn) = ((0.6 * s).cos(), (0.6 * s).sin());
                rest.iter()
                    .enumerate()
                    .map(|(j, p)| {
                        let mut p = *p;
                        if j == 21 {
                            p[1] += 0.5 * s;
                        }
                        if j == 4 || j == 7 || j == 10 {
                            p[2] += 0.1 * (3.0 * s).sin();
                        }
                        // Turn about the root's vertical axis, then walk forward.
                        let (x, z) = (p[0] * c + p[2] * sn, -p[0] * sn + p[2] * c);
                        [x + 0.2 * s, p[1], z + 1.2 * s]
                    })
                    .collect()
            })
            .collect()
    }

    #[test]
    fn mirrored_features_give_the_reflected_joints() {
        let j = motion();
        let (f, _) = process_file(&HUMANML3D, &j, FEET_THRESHOLD).unwrap();
        let m = mirror_features(&HUMANML3D, &f);
        // Positions: exactly the reflection of the recovered joints.
        let (a, b) = (recover_from_ric(&m, 22), mirror(&HUMANML3D, &recover_from_ric(&f, 22)));
        let worst =
            a.iter().flatten().zip(b.iter().flatten()).flat_map(|(p, q)| (0..3).map(move |k| (p[k] - q[k]).abs()));
        assert!(worst.fold(0.0, f64::max) < 1e-5);
        // Every channel close to the features of the mirrored joints, which
        // differ only because the reference skeleton is not quite symmetric
        // (its left hip is 7 mm longer than its right).
        let (g, _) = process_file(&HUMANML3D, &mirror(&HUMANML3D, &j), FEET_THRESHOLD).unwrap();
        // Contacts are thresholds on foot speed and may flip near the threshold.
        let d = Layout::new(22).dim();
        let channels = m.data.iter().zip(&g.data).enumerate();
        let (mut near, mut flips) = (0f32, 0usize);
        for (i, (a, b)) in channels {
            if Layout::new(22).contact().contains(&(i % d)) {
                flips += (a != b) as usize;
            } else {
                near = near.max((a - b).abs());
            }
        }
        assert!(near < 0.05, "largest difference {near}");
        assert!(flips * 10 < 4 * m.frames(), "{flips} contact flips");
        let moved = f.data.iter().zip(&g.data).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
        assert!(moved > 0.1, "the motion is not its own mirror");
        assert_eq!(mirror_features(&HUMANML3D, &m), f, "twice is the identity");
    }
}
