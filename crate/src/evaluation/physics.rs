//! Physical plausibility of a motion from its joint positions (y up, metres,
//! the floor at y = 0 as HumanML3D's processing places it):
//!
//! - foot skating: mean horizontal speed of a foot joint (ankle, toe) over
//!   the frames it is in contact, contact meaning within `CONTACT_HEIGHT` of
//!   the floor (the view of PhysDiff and GMD; sliding feet score high); also
//!   over a band twice as wide (`WIDE_CONTACT_HEIGHT`), a view that the foot
//!   lock, which pins feet within `CONTACT_HEIGHT`, does not define;
//! - floor penetration: mean depth of the lowest joint below the floor;
//! - jitter: mean magnitude of the joints' jerk (third difference), which a
//!   smooth motion keeps small and frame-to-frame noise makes large.

use crate::skeleton::Skeleton;
use serde::Serialize;

/// A foot joint this close to the floor (metres) is in contact.
pub const CONTACT_HEIGHT: f64 = 0.05;
/// The wider band of the second skating view (metres).
pub const WIDE_CONTACT_HEIGHT: f64 = 0.10;

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct PhysicsStats {
    /// Mean horizontal speed of feet in contact, m/s.
    pub skating_m_s: f64,
    /// The same within `WIDE_CONTACT_HEIGHT`, m/s.
    pub skating_wide_m_s: f64,
    /// Fraction of foot-frames in contact.
    pub contact_ratio: f64,
    /// Mean penetration of the lowest joint below the floor, mm.
    pub penetration_mm: f64,
    /// Mean jerk magnitude over joints and frames, m/s³.
    pub jitter_m_s3: f64,
    pub frames: usize,
}

/// The statistics of one motion, `joints[frame][joint] = [x, y, z]` at `fps`.
pub fn physics(joints: &[Vec<[f64; 3]>], skel: &Skeleton, fps: f64) -> PhysicsStats {
    let n = joints.len();
    let feet: Vec<usize> = skel.feet_left.iter().chain(&skel.feet_right).copied().collect();
    let (mut slide, mut contacts, mut foot_frames) = (0.0, 0usize, 0usize);
    let (mut slide_wide, mut contacts_wide) = (0.0, 0usize);
    for t in 1..n {
        for &f in &feet {
            let (a, b) = (joints[t - 1][f], joints[t][f]);
            foot_frames += 1;
            let (height, speed) = (a[1].max(b[1]), ((b[0] - a[0]).powi(2) + (b[2] - a[2]).powi(2)).sqrt() * fps);
            if height < CONTACT_HEIGHT {
                (slide, contacts) = (slide + speed, contacts + 1);
            }
            if height < WIDE_CONTACT_HEIGHT {
                (slide_wide, contacts_wide) = (slide_wide + speed, contacts_wide + 1);
            }
        }
    }
    let penetration =
        joints.iter().map(|p| (-p.iter().map(|j| j[1]).fold(f64::INFINITY, f64::min)).max(0.0)).sum::<f64>();
    let (jerk, jn) = (3..n).map(|t| jerk_at(joints, t, fps)).fold((0.0, 0), |(s, c), (a, b)| (s + a, c + b));
    PhysicsStats {
        skating_m_s: if contacts > 0 { slide / contacts as f64 } else { 0.0 },
        skating_wide_m_s: if contacts_wide > 0 { slide_wide / contacts_wide as f64 } else { 0.0 },
        contact_ratio: if foot_frames > 0 { contacts as f64 / foot_frames as f64 } else { 0.0 },
        penetration_mm: if n > 0 { 1000.0 * penetration / n as f64 } else { 0.0 },
        jitter_m_s3: if jn > 0 { jerk / jn as f64 } else { 0.0 },
        frames: n,
    }
}

/// The summed jerk magnitude (m/s³) of every joint over the third difference
/// ending at frame `t` (≥ 3), and the number of joints.
pub fn jerk_at(joints: &[Vec<[f64; 3]>], t: usize, fps: f64) -> (f64, usize) {
    let frames = joints[t].iter().zip(&joints[t - 1]).zip(&joints[t - 2]).zip(&joints[t - 3]);
    let sum = frames
        .map(|(((a, b), c), e)| (0..3).map(|k| (a[k] - 3.0 * b[k] + 3.0 * c[k] - e[k]).powi(2)).sum::<f64>().sqrt())
        .sum::<f64>();
    (sum * fps.powi(3), joints[t].len())
}

/// Frame-weighted mean of several motions' statistics.
pub fn mean(stats: &[PhysicsStats]) -> PhysicsStats {
    let total: usize = stats.iter().map(|s| s.frames).sum();
    let w =
        |f: fn(&PhysicsStats) -> f64| stats.iter().map(|s| f(s) * s.frames as f64).sum::<f64>() / total.max(1) as f64;
    PhysicsStats {
        skating_m_s: w(|s| s.skating_m_s),
        skating_wide_m_s: w(|s| s.skating_wide_m_s),
        contact_ratio: w(|s| s.contact_ratio),
        penetration_mm: w(|s| s.penetration_mm),
        jitter_m_s3: w(|s| s.jitter_m_s3),
        frames: total,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::HUMANML3D;

    /// The reference skeleton standing with its feet on the floor, moved by `f(t)`.
    fn motion(frames: usize, f: impl Fn(usize) -> [f64; 3]) -> Vec<Vec<[f64; 3]>> {
        let offsets = HUMANML3D.target_offsets();
        let parents = HUMANML3D.parents();
        let mut rest = vec![[0.0; 3]; offsets.len()];
        for j in 0..offsets.len() {
            if let Some(p) = parents[j] {
                rest[j] = [rest[p][0] + offsets[j][0], rest[p][1] + offsets[j][1], rest[p][2] + offsets[j][2]];
            }
        }
        let low = rest.iter().map(|p| p[1]).fold(f64::INFINITY, f64::min);
        (0..frames)
            .map(|t| {
                rest.iter()
                    .map(|p| {
                        let d = f(t);
                        [p[0] + d[0], p[1] - low + d[1], p[2] + d[2]]
                    })
                    .collect()
            })
            .collect()
    }

    #[test]
    fn standing_still_is_clean() {
        let s = physics(&motion(30, |_| [0.0; 3]), &HUMANML3D, 20.0);
        assert!(s.contact_ratio > 0.4, "the feet touch the floor: {s:?}");
        assert_eq!((s.skating_m_s, s.penetration_mm), (0.0, 0.0));
        assert!(s.jitter_m_s3 < 1e-9, "float rounding only: {s:?}");
    }

    #[test]
    fn a_sliding_body_skates_at_its_speed() {
        // 1 cm a frame at 20 fps: 0.2 m/s, constant velocity so no jerk.
        let s = physics(&motion(30, |t| [0.01 * t as f64, 0.0, 0.0]), &HUMANML3D, 20.0);
        assert!((s.skating_m_s - 0.2).abs() < 1e-9, "{s:?}");
        assert!((s.skating_wide_m_s - 0.2).abs() < 1e-9, "{s:?}");
        assert!(s.jitter_m_s3 < 1e-6, "{s:?}");
    }

    #[test]
    fn feet_gliding_just_above_the_narrow_band_skate_in_the_wide_one() {
        // 7 cm up: out of the 5 cm contact band, inside the 10 cm one.
        let s = physics(&motion(30, |t| [0.01 * t as f64, 0.07, 0.0]), &HUMANML3D, 20.0);
        assert_eq!((s.skating_m_s, s.contact_ratio), (0.0, 0.0), "{s:?}");
        assert!((s.skating_wide_m_s - 0.2).abs() < 1e-9, "{s:?}");
    }

    #[test]
    fn sinking_and_shaking_are_measured() {
        let sunk = physics(&motion(10, |_| [0.0, -0.02, 0.0]), &HUMANML3D, 20.0);
        assert!((sunk.penetration_mm - 20.0).abs() < 1e-9, "{sunk:?}");
        let shaky = physics(&motion(40, |t| [if t % 2 == 0 { 0.005 } else { -0.005 }, 0.0, 0.0]), &HUMANML3D, 20.0);
        // Alternating ±5 mm: jerk = 8 × 5 mm × 20³ = 320 m/s³.
        assert!((shaky.jitter_m_s3 - 320.0).abs() < 1e-6, "{shaky:?}");
        let m = mean(&[sunk, shaky]);
        assert_eq!(m.frames, 50);
        assert!((m.penetration_mm - 20.0 * 10.0 / 50.0).abs() < 1e-9);
    }
}
