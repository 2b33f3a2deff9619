//! Foot planting by leg IK: the second half of Kovar et al.'s footskate
//! cleanup (2002). Each foot joint (ankle, toe) that is planted over a run
//! of frames is pinned, horizontally, to where it stood on average over
//! that run, and the leg is bent to reach it: a two-bone IK of hip, knee
//! and ankle that keeps both bone lengths and the knee's own bending plane,
//! then the foot turned from the ankle towards the pinned toe. The root
//! pass of [`super::foot_lock`] moves the body over the feet first, so the
//! IK has little left to correct. Pins fade in and out over a few frames
//! either side of a run, so a released foot does not jump.

use super::kinematics::Pose;
use super::quat::*;
use crate::skeleton::Skeleton;

/// A foot joint lower than this (metres) is planted whatever its label or
/// speed says: a foot at the floor is in contact, and if it moves it slides.
/// (Planting only those slower than 0.9 m/s, the dataset's contact rule,
/// left generated runs and dashes skating: their feet touch down for a
/// frame or two while still moving at 2-3 m/s. On 150 training clips the
/// leg pass then left 0.126 m/s of skating, real motion 0.096; planting
/// every low foot leaves 0.084, jitter 123 → 124 m/s³.)
pub const PLANT_HEIGHT: f64 = 0.05;
/// Frames either side of a planted run over which its pin fades out. (Tried
/// on 60 test prompts of the shipped weights: fading over 5 frames, Gaussian-
/// smoothing the pins along time (σ 1-2 frames) or filling gaps of 1-4 free
/// frames between planted ones lowered the jitter from 171 to 148-172 m/s³ at
/// best while skating rose from 0.17 to as much as 0.42 m/s.)
const FADE: usize = 3;

/// One leg's joints, hip to toe.
struct Leg {
    hip: usize,
    knee: usize,
    ankle: usize,
    toe: usize,
}

fn legs(skel: &Skeleton) -> [Leg; 2] {
    let parents = skel.parents();
    let leg = |[ankle, toe]: [usize; 2]| {
        let knee = parents[ankle].expect("an ankle has a knee");
        Leg { hip: parents[knee].expect("a knee has a hip"), knee, ankle, toe }
    };
    [leg(skel.feet_left), leg(skel.feet_right)]
}

/// Which of the four foot joints (`skel.contact_joints`, the contact
/// labels' order) are planted at each frame: labelled so (`labels[t]`, in
/// [0, 1]), or lower than `PLANT_HEIGHT`.
pub fn planted(skel: &Skeleton, joints: &[Pose], labels: &[[f32; 4]]) -> Vec<[bool; 4]> {
    let feet = skel.contact_joints;
    (0..joints.len())
        .map(|t| {
            std::array::from_fn(|k| labels.get(t).is_some_and(|l| l[k] >= 0.5) || joints[t][feet[k]][1] < PLANT_HEIGHT)
        })
        .collect()
}

/// For each frame, the horizontal offset that pins one joint's planted run
/// to its mean position, and the weight to apply it with: 1 inside a run,
/// fading to 0 over `FADE` frames outside it (the edge frame's offset).
fn pins(path: &[Vec3], planted: &[bool]) -> Vec<(Vec3, f64)> {
    let n = path.len();
    let mut out = vec![([0.0; 3], 0.0); n];
    let mut t = 0;
    while t < n {
        if !planted[t] {
            t += 1;
            continue;
        }
        let start = t;
        while t < n && planted[t] {
            t += 1;
        }
        let run = &path[start..t];
        let mean = scale(run.iter().fold([0.0; 3], |a, p| add(a, *p)), 1.0 / run.len() as f64);
        let to_mean = |p: Vec3| [mean[0] - p[0], 0.0, mean[2] - p[2]];
        for s in start..t {
            out[s] = (to_mean(path[s]), 1.0);
        }
        // Outside the run the pin keeps the edge frame's offset, fading.
        for k in 1..=FADE {
            let w = 1.0 - k as f64 / (FADE + 1) as f64;
            for (s, edge) in [(start.checked_sub(k), start), (Some(t - 1 + k).filter(|&s| s < n), t - 1)] {
                if let Some(s) = s {
                    if !planted[s] && w > out[s].1 {
                        out[s] = (to_mean(path[edge]), w);
                    }
                }
            }
        }
    }
    out
}

/// The knee that brings the ankle to `target` with the hip fixed, keeping
/// the thigh and shin lengths and the side the knee bends to. Returns the
/// knee and the ankle reached (the target, if the leg is long enough).
fn two_bone(hip: Vec3, knee: Vec3, ankle: Vec3, target: Vec3) -> (Vec3, Vec3) {
    let (l1, l2) = (norm(sub(knee, hip)), norm(sub(ankle, knee)));
    let reach = sub(target, hip);
    let d = norm(reach).clamp((l1 - l2).abs(), l1 + l2).max(1e-9);
    let u = if norm(reach) > 1e-9 { normalize(reach) } else { normalize(sub(ankle, hip)) };
    // The knee's bending direction: its old offset from the hip, less the part along the new axis.
    let k = sub(knee, hip);
    let mut bend = sub(k, scale(u, dot(k, u)));
    if norm(bend) < 1e-9 {
        bend = cross(u, [1.0, 0.0, 0.0]);
    }
    let along = (l1 * l1 - l2 * l2 + d * d) / (2.0 * d);
    let height = (l1 * l1 - along * along).max(0.0).sqrt();
    (add(hip, add(scale(u, along), scale(normalize(bend), height))), add(hip, scale(u, d)))
}

/// The toe `foot` away from the ankle, towards `aim`, but no lower than
/// `floor`: a foot aimed at a toe it cannot reach would otherwise overshoot
/// into the ground.
fn aim_toe(ankle: Vec3, aim: Vec3, foot: f64, floor: f64) -> Vec3 {
    let toe = add(ankle, scale(normalize(sub(aim, ankle)), foot));
    let drop = floor - ankle[1];
    if toe[1] >= floor || drop.abs() >= foot {
        return toe;
    }
    let across = normalize([toe[0] - ankle[0], 0.0, toe[2] - ankle[2]]);
    add(ankle, add(scale(across, (foot * foot - drop * drop).sqrt()), [0.0, drop, 0.0]))
}

/// Pin the planted foot joints of `joints` in place, bending the legs to
/// reach them. Hips and everything above are untouched; bone lengths are kept.
pub fn plant_feet(skel: &Skeleton, joints: &mut [Pose], planted: &[[bool; 4]]) {
    for (side, leg) in legs(skel).iter().enumerate() {
        let column = |j: usize| joints.iter().map(|p| p[j]).collect::<Vec<_>>();
        let flags = |k: usize| planted.iter().map(|p| p[2 * side + k]).collect::<Vec<_>>();
        let ankle_pins = pins(&column(leg.ankle), &flags(0));
        let toe_pins = pins(&column(leg.toe), &flags(1));
        for (t, p) in joints.iter_mut().enumerate() {
            let ((da, wa), (dt, wt)) = (ankle_pins[t], toe_pins[t]);
            if wa == 0.0 && wt == 0.0 {
                continue;
            }
            let (hip, knee, ankle, toe) = (p[leg.hip], p[leg.knee], p[leg.ankle], p[leg.toe]);
            let foot = norm(sub(toe, ankle));
            let toe_target = add(toe, scale(dt, wt));
            // A pinned toe under a free heel: the ankle turns about the toe.
            let pivot = sub(add(toe_target, scale(normalize(sub(ankle, toe_target)), foot)), ankle);
            let target = add(add(ankle, scale(da, wa)), scale(pivot, wt * (1.0 - wa)));
            let (knee, ankle_at) = two_bone(hip, knee, ankle, target);
            // An unpinned toe rides with the ankle; a pinned one is aimed at.
            let aim = add(toe_target, scale(sub(ankle_at, ankle), 1.0 - wt));
            let toe_at = aim_toe(ankle_at, aim, foot, toe[1].min(0.0));
            // A degenerate leg (a zero-length bone) has no direction to solve along: keep it.
            if [knee, ankle_at, toe_at].iter().flatten().all(|v| v.is_finite()) {
                p[leg.knee] = knee;
                p[leg.ankle] = ankle_at;
                p[leg.toe] = toe_at;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::HUMANML3D;

    fn rest() -> Pose {
        let offsets = HUMANML3D.target_offsets();
        let mut p = vec![[0.0; 3]; offsets.len()];
        for (j, parent) in HUMANML3D.parents().iter().enumerate() {
            if let Some(q) = parent {
                p[j] = add(p[*q], offsets[j]);
            }
        }
        let low = p.iter().map(|v| v[1]).fold(f64::INFINITY, f64::min);
        p.iter().map(|v| [v[0], v[1] - low, v[2]]).collect()
    }

    #[test]
    fn two_bone_reaches_and_keeps_lengths() {
        let (hip, knee, ankle) = ([0.0, 1.0, 0.0], [0.0, 0.55, 0.05], [0.0, 0.1, 0.0]);
        let target = [0.04, 0.12, 0.03];
        let (k, a) = two_bone(hip, knee, ankle, target);
        assert!(norm(sub(a, target)) < 1e-9, "reached: {a:?}");
        assert!((norm(sub(k, hip)) - norm(sub(knee, hip))).abs() < 1e-9);
        assert!((norm(sub(a, k)) - norm(sub(ankle, knee))).abs() < 1e-9);
        assert!(k[2] > 0.0, "the knee still bends forward: {k:?}");
        // Out of reach: the leg straightens towards the target.
        let (_, a) = two_bone(hip, knee, ankle, [0.0, -1.0, 0.0]);
        assert!((norm(sub(a, hip)) - (norm(sub(knee, hip)) + norm(sub(ankle, knee)))).abs() < 1e-5);
    }

    #[test]
    fn a_sliding_planted_foot_is_pinned_and_the_rest_kept() {
        // Knees bent (the pelvis 6 cm lower); the left foot slides 5 mm a frame
        // while labelled planted, then lifts; the right foot stands.
        let legs = legs(&HUMANML3D);
        let (hip, knee, ankle, toe) = (legs[0].hip, legs[0].knee, legs[0].ankle, legs[0].toe);
        let mut base = rest();
        let feet: Vec<usize> = legs.iter().flat_map(|l| [l.knee, l.ankle, l.toe]).collect();
        for j in (0..22).filter(|j| !feet.contains(j)) {
            base[j][1] -= 0.06;
        }
        let mut joints: Vec<Pose> = (0..30usize)
            .map(|t| {
                let mut p = base.clone();
                let shift = [0.0, 0.02 * t.saturating_sub(20) as f64, 0.005 * (t.min(20) as f64 - 10.0)];
                for j in [ankle, toe] {
                    p[j] = add(p[j], shift);
                }
                for l in &legs {
                    p[l.knee] = two_bone(p[l.hip], base[l.knee], p[l.ankle], p[l.ankle]).0;
                }
                p
            })
            .collect();
        let before = joints.clone();
        let labels: Vec<[f32; 4]> =
            (0..30).map(|t| [(t <= 20) as u8 as f32, (t <= 20) as u8 as f32, 1.0, 1.0]).collect();
        let flags = planted(&HUMANML3D, &joints, &labels);
        assert!(flags[5][0] && !flags[25][0] && !flags[25][1], "labelled is planted, lifted is not");
        plant_feet(&HUMANML3D, &mut joints, &flags);
        let slide = |p: &[Pose], j: usize, t: usize| {
            norm(sub([p[t + 1][j][0], 0.0, p[t + 1][j][2]], [p[t][j][0], 0.0, p[t][j][2]]))
        };
        for (t, flag) in flags.iter().enumerate().take(20) {
            assert!(
                slide(&joints, ankle, t) < 1e-6 && slide(&joints, toe, t) < 1e-6,
                "pinned at frame {t}: {} {} {flag:?}",
                slide(&joints, ankle, t),
                slide(&joints, toe, t),
            );
            assert!(slide(&before, ankle, t) > 0.0049);
        }
        for (t, (p, q)) in joints.iter().zip(&before).enumerate() {
            let bone = |p: &Pose, a: usize, b: usize| norm(sub(p[a], p[b]));
            for (a, b) in [(hip, knee), (knee, ankle), (ankle, toe)] {
                assert!((bone(p, a, b) - bone(q, a, b)).abs() < 1e-9, "bone {a}-{b} keeps its length at frame {t}");
            }
            for j in (0..22).filter(|j| ![knee, ankle, toe].contains(j)) {
                assert!(norm(sub(p[j], q[j])) < 1e-12, "joint {j} untouched at frame {t}");
            }
        }
        // The pin fades out after the run instead of letting the foot jump back.
        let jump = |t: usize| norm(sub(joints[t + 1][ankle], joints[t][ankle]));
        assert!((20..26).all(|t| jump(t) < 0.04), "{:?}", (20..26).map(jump).collect::<Vec<_>>());
    }

    #[test]
    fn a_low_foot_is_planted_without_a_label_however_fast() {
        let mut joints = vec![rest(); 4];
        let toe = HUMANML3D.feet_left[1];
        assert!(joints[0][toe][1] < PLANT_HEIGHT, "the rest toe is on the floor");
        joints[2][toe][0] += 0.2; // 4 m/s at 20 fps between frames 1 and 2, along the floor: sliding
        joints[3][toe][1] += PLANT_HEIGHT; // lifted
        let flags = planted(&HUMANML3D, &joints, &[]);
        assert!(flags[0][1] && flags[1][1] && flags[2][1] && !flags[3][1], "{flags:?}");
    }

    #[test]
    fn an_aimed_toe_stays_above_the_floor() {
        // The toe target lies 5 cm from an ankle 8 cm up; a 14 cm foot would overshoot to y < 0.
        let toe = aim_toe([0.0, 0.08, 0.0], [0.0, 0.03, 0.02], 0.14, 0.0);
        assert!(toe[1].abs() < 1e-12 && (norm(sub(toe, [0.0, 0.08, 0.0])) - 0.14).abs() < 1e-12, "{toe:?}");
        assert!(toe[2] > 0.1, "still pointing forward: {toe:?}");
        let free = aim_toe([0.0, 0.08, 0.0], [0.0, 0.08, 1.0], 0.14, 0.0);
        assert!(norm(sub(free, [0.0, 0.08, 0.14])) < 1e-12);
    }

    #[test]
    fn a_zero_length_foot_gives_no_nan() {
        let mut joints = vec![rest(); 5]; // the middle frame sits at the mean: a zero offset
        let [ankle, toe] = HUMANML3D.feet_left;
        for (t, p) in joints.iter_mut().enumerate() {
            p[ankle][2] += 0.01 * t as f64;
            p[toe] = p[ankle];
        }
        plant_feet(&HUMANML3D, &mut joints, &[[true; 4]; 5]);
        assert!(joints.iter().flatten().flatten().all(|v| v.is_finite()), "no NaN from a zero-length foot");
        assert!(joints.iter().all(|p| norm(sub(p[toe], p[ankle])) < 1e-12), "the foot keeps its zero length");
    }

    #[test]
    fn pins_fade_out_beside_a_run() {
        let path: Vec<Vec3> = (0..12).map(|t| [0.01 * t as f64, 0.0, 0.0]).collect();
        let planted: Vec<bool> = (0..12).map(|t| (4..8).contains(&t)).collect();
        let p = pins(&path, &planted);
        assert_eq!(p[5].1, 1.0);
        assert!((p[5].0[0] - (0.055 - 0.05)).abs() < 1e-12, "the run's mean, 5.5 cm: {:?}", p[5]);
        assert!(p[3].1 > p[2].1 && p[2].1 > p[1].1 && p[0].1 == 0.0 && p[11].1 == 0.0, "{p:?}");
    }
}
