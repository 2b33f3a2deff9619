//! The source rigs of `../shared/data` mapped onto the HumanML3D skeleton:
//! bones of plausible length, an upright body, feet on the floor, and left
//! on the left.

// Native only: the browser suite is tests/browser/main.rs.
#![cfg(not(target_arch = "wasm32"))]

use salad::data::retarget::{detect_rig, resample};
use salad::motion::features::{canonicalize, process_file, FEET_THRESHOLD};
use salad::motion::quat::*;
use salad::HUMANML3D;
use std::path::PathBuf;

fn shared(p: &str) -> PathBuf {
    let dir = std::env::var("SALAD_SHARED_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|_| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data"));
    dir.join(p)
}

fn check(path: &str, rig: &str, fps: Option<f64>) {
    let m = salad::bvh::read_file(&shared(path)).unwrap();
    let r = detect_rig(&m).unwrap();
    assert_eq!(r.name, rig, "{path}");
    let raw = r.map(&m).unwrap();
    let joints = resample(&raw, fps.unwrap_or(1.0 / m.frame_time), 20.0);
    assert!(joints.len() > 40, "{path}: {} frames", joints.len());
    let p = &joints[0];
    let bone = |a: usize, b: usize| norm(sub(p[a], p[b]));
    // Source bone lengths before retargeting (metres).
    for (a, b, lo, hi, what) in [
        (1, 4, 0.30, 0.55, "thigh"),
        (4, 7, 0.30, 0.55, "shin"),
        (16, 18, 0.20, 0.40, "upper arm"),
        (18, 20, 0.17, 0.35, "forearm"),
        (0, 3, 0.05, 0.30, "lower spine"),
        (9, 12, 0.01, 0.30, "upper spine"),
        (1, 2, 0.10, 0.35, "hip width"),
    ] {
        let l = bone(a, b);
        assert!(l > lo && l < hi, "{path}: {what} {l:.3} m outside [{lo}, {hi}]");
    }
    let c = canonicalize(&HUMANML3D, &joints);
    let f0 = &c[0];
    // Upright: head over chest over pelvis, spine within 35° of vertical.
    assert!(f0[15][1] > f0[9][1] && f0[9][1] > f0[0][1] && f0[0][1] > f0[4][1], "{path}: not upright");
    let spine = normalize(sub(f0[12], f0[0]));
    assert!(spine[1] > 35f64.to_radians().cos(), "{path}: spine {spine:?}");
    // Facing +Z with the performer's left at +X.
    assert!(f0[1][0] > f0[2][0] && f0[16][0] > f0[17][0], "{path}: left and right swapped");
    // Feet on the floor: the lowest joint of the clip is a foot joint at y = 0,
    // and in the first frame a foot is within 5 cm of the floor.
    let lowest = c.iter().flat_map(|p| p.iter().enumerate()).min_by(|a, b| a.1[1].total_cmp(&b.1[1])).unwrap();
    assert!([7, 8, 10, 11].contains(&lowest.0), "{path}: lowest joint {}", lowest.0);
    let foot0 = [7, 8, 10, 11].iter().map(|&j| f0[j][1]).fold(f64::INFINITY, f64::min);
    assert!(foot0 < 0.05, "{path}: feet {foot0:.3} m above the floor in frame 0");
    let height = f0[15][1] - foot0;
    assert!(height > 1.3 && height < 1.9, "{path}: head height {height:.2}");
    let (feat, _) = process_file(&HUMANML3D, &joints, FEET_THRESHOLD).unwrap();
    assert_eq!(feat.frames(), joints.len() - 1);
    assert!(feat.data.iter().all(|v| v.is_finite()));
}

#[test]
fn bandai_dataset1() {
    check("bandai-namco/dataset-1/data/dataset-1_walk_normal_001.bvh.gz", "bandai-namco", None);
    check("bandai-namco/dataset-1/data/dataset-1_bow_old_001.bvh.gz", "bandai-namco", None);
}

#[test]
fn bandai_dataset2() {
    check("bandai-namco/dataset-2/data/dataset-2_wave-left-hand_elderly_001.bvh.gz", "bandai-namco", None);
}

#[test]
fn cmu_motionbuilder_rig() {
    check("cmu/bvh/02_01.bvh.gz", "cmu-motionbuilder", Some(120.0));
}

#[test]
fn cmu_asf_rigs() {
    check("cmu/bvh/16_01.bvh.gz", "cmu-asf", Some(120.0));
    check("cmu/bvh/75_17.bvh.gz", "cmu-asf-named", Some(60.0));
}

#[test]
fn unknown_rig_is_an_error() {
    let text = "HIERARCHY\nROOT a\n{\n OFFSET 0 0 0\n CHANNELS 3 Xposition Yposition Zposition\n End Site\n {\n  OFFSET 0 1 0\n }\n}\nMOTION\nFrames: 1\nFrame Time: 0.1\n0 0 0\n";
    let m = salad::bvh::read_bytes(text.as_bytes()).unwrap();
    let e = detect_rig(&m).unwrap_err();
    assert!(e.contains("unknown skeleton"), "{e}");
}
