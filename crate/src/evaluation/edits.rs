//! How an edit keeps its source and how it joins what it regenerates: the
//! distance of kept frames and kept body parts from the source, and the jerk
//! at a seam against the jerk of the rest of the motion.

use super::physics::jerk_at;
use crate::motion::Features;

/// Joints of each latent body part (`pipeline::inpaint::PART_NAMES` order):
/// root, left leg, right leg, spine, left arm, right arm, head.
pub const PART_JOINTS: [&[usize]; 7] =
    [&[0], &[1, 4, 7, 10], &[2, 5, 8, 11], &[3, 6, 9], &[13, 16, 18, 20], &[14, 17, 19, 21], &[12, 15]];

type Pose = Vec<[f64; 3]>;

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// A joint of frame `t` in the root's facing frame (HumanML3D's `ric`
/// features, channels `4 + 3(j − 1)`); joint 0 is the root itself.
fn ric(f: &Features, t: usize, j: usize) -> [f64; 3] {
    let r = f.row(t);
    let k = 4 + 3 * (j - 1);
    [r[k] as f64, r[k + 1] as f64, r[k + 2] as f64]
}

/// Mean joint distance (mm) over the frames of `ranges`, joints in the root's
/// facing frame: the poses kept. (Where a kept range follows a regenerated
/// one, its place and heading in the world follow what was regenerated: the
/// features carry the root's velocities.) None when no frame is in both.
pub fn kept_frames_mm(source: &Features, out: &Features, ranges: &[[usize; 2]]) -> Option<f64> {
    let n = source.frames().min(out.frames());
    let (mut sum, mut count) = (0.0, 0usize);
    for &[a, b] in ranges {
        for t in a..b.min(n) {
            for j in 1..22 {
                sum += dist(ric(source, t, j), ric(out, t, j));
                count += 1;
            }
        }
    }
    (count > 0).then(|| 1000.0 * sum / count as f64)
}

/// Mean distance (mm) of the kept parts' joints from the source's over all
/// frames: joints in the root's facing frame (HumanML3D's `ric` features),
/// the root part by its path in the world. None for no parts.
pub fn kept_parts_mm(source: (&Features, &[Pose]), out: (&Features, &[Pose]), parts: &[usize]) -> Option<f64> {
    let n = source.0.frames().min(out.0.frames()).min(source.1.len()).min(out.1.len());
    let (mut sum, mut count) = (0.0, 0usize);
    for &p in parts {
        for &j in PART_JOINTS[p] {
            for t in 0..n {
                sum += if j == 0 {
                    dist(source.1[t][0], out.1[t][0])
                } else {
                    dist(ric(source.0, t, j), ric(out.0, t, j))
                };
                count += 1;
            }
        }
    }
    (count > 0).then(|| 1000.0 * sum / count as f64)
}

/// Mean jerk magnitude (m/s³) of all joints over the third differences that
/// end within `half` frames of `frame`: the seam's jerk.
pub fn jerk_near(joints: &[Pose], frame: usize, half: usize, fps: f64) -> Option<f64> {
    let near = (3..joints.len()).filter(|&t| t + half >= frame && t <= frame + half);
    let (sum, count) = near.map(|t| jerk_at(joints, t, fps)).fold((0.0, 0), |(s, c), (a, b)| (s + a, c + b));
    (count > 0).then(|| sum / count as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn part_joints_cover_the_skeleton_once_and_mirror() {
        let mut all: Vec<usize> = PART_JOINTS.iter().flat_map(|p| p.iter().copied()).collect();
        all.sort_unstable();
        assert_eq!(all, (0..22).collect::<Vec<_>>());
        let m = crate::HUMANML3D.mirror;
        for (p, q) in crate::skeleton::topology::BODY_PART_MIRROR.iter().enumerate() {
            let mut mirrored: Vec<usize> = PART_JOINTS[p].iter().map(|&j| m[j]).collect();
            mirrored.sort_unstable();
            assert_eq!(mirrored, PART_JOINTS[*q].to_vec(), "part {p}");
        }
    }

    #[test]
    fn measures_see_what_moved() {
        let pose = |x: f64| -> Pose { (0..22).map(|j| [x + j as f64 * 0.01, 1.0, 0.0]).collect() };
        let a: Vec<Pose> = (0..10).map(|t| pose(t as f64 * 0.1)).collect();
        let mut b = a.clone();
        b[7][5][1] += 0.022; // one joint of one frame, 22 mm
        let f = Features { dim: 263, data: (0..10 * 263).map(|i| (i % 7) as f32 * 0.1).collect() };
        let mut g = f.clone();
        g.row_mut(7)[4 + 3 * 4 + 1] += 0.021; // joint 5, 21 mm
        assert_eq!(kept_frames_mm(&f, &g, &[[0, 5]]), Some(0.0));
        assert!((kept_frames_mm(&f, &g, &[[7, 8]]).unwrap() - 1.0).abs() < 1e-4, "21 mm over 21 joints");
        assert_eq!(kept_frames_mm(&f, &g, &[[20, 30]]), None);
        assert!((kept_parts_mm((&f, &a), (&g, &a), &[2]).unwrap() - 21.0 / 40.0).abs() < 1e-4, "right leg, 10 frames");
        assert_eq!(kept_parts_mm((&f, &a), (&g, &a), &[4]), Some(0.0));
        // Steady motion has no jerk; a bump has it near the bump only.
        assert!(jerk_near(&a, 5, 2, 20.0).unwrap() < 1e-6);
        assert!(jerk_near(&b, 7, 1, 20.0).unwrap() > 1.0);
        assert!(jerk_near(&b, 2, 1, 20.0).unwrap() < 1e-6);
    }
}
