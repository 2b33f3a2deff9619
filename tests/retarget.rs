//! The source rigs of `../shared/data` mapped onto the HumanML3D skeleton:
//! bones of plausible length, an upright body, feet on the floor, and left
//! on the left.

// Native only: the browser suite is tests/browser/main.rs.
#![cfg(not(target_arch = "wasm32"))]

mod common;
use salad::bvh::BvhMotion;
use salad::data::amc::read_files;
use salad::data::retarget::{detect_rig, resample};
use salad::motion::features::{canonicalize, process_file, FEET_THRESHOLD};
use salad::motion::quat::*;
use salad::HUMANML3D;
use std::path::PathBuf;

fn shared(p: &str) -> PathBuf {
    common::shared_dir().join(p)
}

/// A motion file of the shared data: BVH, or AMC (`asf` given) at `fps`.
fn read(path: &str, asf: Option<&str>, fps: Option<f64>) -> BvhMotion {
    match asf {
        None => salad::bvh::read_file(&shared(path)).unwrap(),
        Some(a) => read_files(&shared(a), &shared(path), fps.unwrap()).unwrap(),
    }
}

fn check(path: &str, rig: &str, fps: Option<f64>) {
    check_motion(&read(path, None, fps), path, rig, fps)
}

fn check_motion(m: &BvhMotion, path: &str, rig: &str, fps: Option<f64>) {
    let r = detect_rig(m).unwrap();
    assert_eq!(r.name, rig, "{path}");
    let raw = r.map(m).unwrap();
    let joints = resample(&raw, fps.unwrap_or(1.0 / m.frame_time), 20.0);
    assert!(joints.len() > 20, "{path}: {} frames", joints.len());
    let p = &joints[0];
    let bone = |a: usize, b: usize| norm(sub(p[a], p[b]));
    // Source bone lengths before retargeting (metres).
    for (a, b, lo, hi, what) in [
        (1, 4, 0.30, 0.55, "thigh"),
        (4, 7, 0.30, 0.55, "shin"),
        (16, 18, 0.20, 0.40, "upper arm"),
        (18, 20, 0.15, 0.35, "forearm"),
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
    let Some(_) = common::shared_data() else { return };
    check("bandai-namco/dataset-1/data/dataset-1_walk_normal_001.bvh.gz", "bandai-namco", None);
    check("bandai-namco/dataset-1/data/dataset-1_bow_old_001.bvh.gz", "bandai-namco", None);
}

#[test]
fn bandai_dataset2() {
    let Some(_) = common::shared_data() else { return };
    check("bandai-namco/dataset-2/data/dataset-2_wave-left-hand_elderly_001.bvh.gz", "bandai-namco", None);
}

#[test]
fn cmu_motionbuilder_rig() {
    let Some(_) = common::shared_data() else { return };
    check("cmu/bvh/02_01.bvh.gz", "cmu-motionbuilder", Some(120.0));
}

#[test]
fn cmu_asf_rigs() {
    let Some(_) = common::shared_data() else { return };
    check("cmu/bvh/16_01.bvh.gz", "cmu-asf", Some(120.0));
    check("cmu/bvh/75_17.bvh.gz", "cmu-asf-named", Some(60.0));
}

/// Every source rig on the repository's synthetic tree (`tests/common/mocap_tree.rs`, a
/// made-up walk per rig): these checks run without the shared data too.
#[test]
fn every_rig_of_the_fixture_tree() {
    let d = common::mocap_tree::dir();
    for (path, rig, fps) in [
        ("bandai-namco/dataset-1/data/dataset-1_walk_normal_901.bvh.gz", "bandai-namco", None),
        ("cmu/bvh/90_01.bvh.gz", "cmu-motionbuilder", Some(30.0)),
        ("cmu/bvh/90_02.bvh.gz", "cmu-asf", Some(30.0)),
        ("cmu/bvh/90_03.bvh.gz", "cmu-asf-named", Some(30.0)),
        ("cmu/iclone-bvh/92_91.bvh.gz", "cc-base", Some(30.0)),
    ] {
        check_motion(&salad::bvh::read_file(&d.join(path)).unwrap(), path, rig, fps);
    }
    let amc = read_files(&d.join("cmu/amc/91.asf"), &d.join("cmu/amc/91_01.amc.gz"), 30.0).unwrap();
    check_motion(&amc, "cmu/amc/91_01.amc.gz", "vicon-asf-amc", Some(30.0));
}

/// A BVH a user brings, as bytes (what the browser reads) or as a file: the same
/// features; bad bytes are errors that name the file.
#[test]
fn a_users_bvh_bytes_become_features() {
    use salad::data::convert::{bvh_bytes_features, motion_file_features};
    let path = common::mocap_tree::dir().join("cmu/iclone-bvh/92_91.bvh.gz");
    let f = bvh_bytes_features(&std::fs::read(&path).unwrap(), "92_91.bvh.gz").unwrap();
    assert_eq!(f.dim, 263);
    assert!((55..=60).contains(&f.frames()), "3 s at 20 fps: {} frames", f.frames());
    assert_eq!(motion_file_features(&path).unwrap(), f);
    let text = salad::bvh::gunzip_if_compressed(&std::fs::read(&path).unwrap()).unwrap().into_owned();
    assert_eq!(bvh_bytes_features(&text, "92_91.bvh").unwrap(), f, "text or gzip alike");
    let e = bvh_bytes_features(b"HIERARCHY\nROOT x\n{ nonsense", "bad.bvh").unwrap_err().to_string();
    assert!(e.contains("bad.bvh") && e.contains("line"), "{e}");
    let alien = "HIERARCHY\nROOT a\n{\n OFFSET 0 0 0\n CHANNELS 3 Xposition Yposition Zposition\n End Site\n {\n  OFFSET 0 1 0\n }\n}\nMOTION\nFrames: 2\nFrame Time: 0.1\n0 0 0\n0 0 0\n";
    let e = bvh_bytes_features(alien.as_bytes(), "alien.bvh").unwrap_err().to_string();
    assert!(e.contains("alien.bvh") && e.contains("unknown skeleton"), "{e}");
    let e = bvh_bytes_features(&[0x1f, 0x8b, 1, 2, 3], "broken.bvh.gz").unwrap_err().to_string();
    assert!(e.contains("broken.bvh.gz") && e.contains("gzip"), "{e}");
}

#[test]
fn unknown_rig_is_an_error() {
    let text = "HIERARCHY\nROOT a\n{\n OFFSET 0 0 0\n CHANNELS 3 Xposition Yposition Zposition\n End Site\n {\n  OFFSET 0 1 0\n }\n}\nMOTION\nFrames: 1\nFrame Time: 0.1\n0 0 0\n";
    let m = salad::bvh::read_bytes(text.as_bytes()).unwrap();
    let e = detect_rig(&m).unwrap_err().to_string();
    assert!(e.contains("unknown skeleton") && e.contains("2 nodes: a, a/End"), "{e}");
}

#[test]
fn vicon_asf_amc_rig() {
    let Some(_) = common::shared_data() else { return };
    for (amc, asf) in [
        ("hdm05/HDM_bd_squat1Reps_001_120.amc.gz", "hdm05/HDM_bd.asf"),
        ("cmu/amc/02_05.amc.gz", "cmu/amc/02.asf"),
        ("hdm05/HDM_bd_sneak2StepsLStart_001_120.amc.gz", "hdm05/HDM_bd.asf"),
        ("hdm05/HDM_tr_depositFloorR_027_120.amc.gz", "hdm05/HDM_tr.asf"),
    ] {
        check_motion(&read(amc, Some(asf), Some(120.0)), amc, "vicon-asf-amc", Some(120.0));
    }
}

/// The iClone takes are said to start with a prepended T-pose frame; forward kinematics
/// shows none: the first frame moves to the second as little as any later frame does, with
/// the hands as close together. So the rig drops nothing (a rest pose that jumps would
/// be dropped by `leading_rest_frames` in any case).
#[test]
fn cc_base_rig_and_its_first_frames() {
    let Some(_) = common::shared_data() else { return };
    for take in ["05_02", "06_02", "06_15"] {
        let path = format!("cmu/iclone-bvh/{take}.bvh.gz");
        check(&path, "cc-base", Some(60.0));
        let m = read(&path, None, None);
        let rig = detect_rig(&m).unwrap();
        assert_eq!(rig.map(&m).unwrap().len(), m.frames());
        let step = |t: usize| {
            m.positions[t].iter().zip(&m.positions[t + 1]).map(|(a, b)| norm(sub(*a, *b))).fold(0.0, f64::max)
        };
        let later = (1..20).map(step).fold(0.0, f64::max);
        assert!(step(0) <= later, "{take}: the first frame jumps {:.1} cm, later steps at most {later:.1}", step(0));
        let (l, r) = (m.node("CC_Base_L_Hand").unwrap(), m.node("CC_Base_R_Hand").unwrap());
        let span = |t: usize| norm(sub(m.positions[t][l], m.positions[t][r])) * 0.01;
        assert!(
            span(0) < 1.2 && (span(0) - span(1)).abs() < 0.05,
            "{take}: hands {:.2} m apart in frame 0, {:.2} in frame 1",
            span(0),
            span(1)
        );
    }
}

/// HDM05 clips read from ASF/AMC, measured as the data's README reports them.
#[test]
fn asf_amc_reader_on_hdm05_clips() {
    let Some(_) = common::shared_data() else { return };
    let height = |m: &BvhMotion, node: &str| -> Vec<f64> {
        let floor = m.positions.iter().flatten().map(|p| p[1]).fold(f64::INFINITY, f64::min);
        let i = m.node(node).unwrap();
        m.positions.iter().map(|p| p[i][1] - floor).collect()
    };
    let fold = |v: &[f64]| {
        (v.iter().cloned().fold(f64::INFINITY, f64::min), v.iter().cloned().fold(f64::NEG_INFINITY, f64::max))
    };
    let squat = read("hdm05/HDM_bd_squat1Reps_001_120.amc.gz", Some("hdm05/HDM_bd.asf"), Some(120.0));
    let head = height(&squat, "head/End");
    let (low, _) = fold(&head);
    assert!((head[0] - 1.62).abs() < 0.04 && (low - 1.13).abs() < 0.04, "squat: head {:.2} -> {low:.2} m", head[0]);
    let kick = read("hdm05/HDM_bd_kickLFront1Reps_001_120.amc.gz", Some("hdm05/HDM_bd.asf"), Some(120.0));
    let (_, top) = fold(&height(&kick, "lfoot"));
    let (_, right) = fold(&height(&kick, "rfoot"));
    assert!((top - 1.27).abs() < 0.06 && right < 0.4, "kick: left foot {top:.2} m, right {right:.2} m");
    let jog = read("hdm05/HDM_bd_jogLeftCircle4StepsRstart_001_120.amc.gz", Some("hdm05/HDM_bd.asf"), Some(120.0));
    let r = jog.node("root").unwrap();
    let n = jog.frames();
    let mid = &jog.positions[n / 5..n * 4 / 5];
    let path: f64 =
        mid.windows(2).map(|w| ((w[1][r][0] - w[0][r][0]).powi(2) + (w[1][r][2] - w[0][r][2]).powi(2)).sqrt()).sum();
    let speed = path / ((mid.len() - 1) as f64 / 120.0);
    assert!((speed - 1.7).abs() < 0.25, "jog: root at {speed:.2} m/s");
    let lie = read("hdm05/HDM_bd_lieDownFloor_001_120.amc.gz", Some("hdm05/HDM_bd.asf"), Some(120.0));
    assert!(fold(&height(&lie, "head")).0 < 0.15, "lying down brings the head to the floor");
}

#[test]
fn malformed_amc_names_file_and_line() {
    let Some(_) = common::shared_data() else { return };
    let asf = std::fs::read(shared("hdm05/HDM_bd.asf")).unwrap();
    let good = "#!OML:ASF x\n:FULLY-SPECIFIED\n:DEGREES\n1\nroot 0 17 0 0 0 0\nlowerback 1 2\n";
    let e =
        salad::data::amc::read_bytes(&asf, good.as_bytes(), 120.0, ("HDM_bd.asf", "bad.amc")).unwrap_err().to_string();
    assert!(e.starts_with("bad.amc:6: lowerback has 2 values"), "{e}");
    let e = read_files(&shared("hdm05/HDM_bd.asf"), &shared("hdm05/missing.amc.gz"), 120.0).unwrap_err().to_string();
    assert!(e.contains("missing.amc.gz"), "{e}");
}

/// The ASF/AMC reader on the repository's own fixture (no shared data needed): the
/// unit scale (inches over `:units length`), the root's path, bone lengths held in
/// every frame, and one rotation worked out by hand.
#[test]
fn asf_amc_fixture_by_hand() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/mocap");
    let m = read_files(&dir.join("tiny.asf"), &dir.join("tiny.amc"), 120.0).unwrap();
    assert_eq!(m.names, ["root", "lfemur", "ltibia", "ltibia/End", "lowerback", "lowerback/End"]);
    assert_eq!(m.frames(), 3);
    let s = 0.0254 / 0.45; // metres per file unit
    let close = |a: Vec3, b: Vec3| norm(sub(a, b)) < 1e-9;
    assert!(close(m.positions[0][0], [0.0, 36.0 * s, 0.0]));
    assert!(close(m.positions[2][0], [1.0 * s, 36.0 * s, 2.0 * s]));
    for p in &m.positions {
        assert!((norm(sub(p[2], p[1])) - 7.34 * s).abs() < 1e-9, "femur length");
        assert!((norm(sub(p[3], p[2])) - 6.98 * s).abs() < 1e-9, "tibia length");
        assert!((norm(sub(p[5], p[4])) - 2.0 * s).abs() < 1e-9, "lower back length");
        assert!(close(p[1], p[0]) && close(p[4], p[0]), "both chains start at the root");
    }
    // Frame 1: the lower back (direction +y, axis 0 0 0) turned 5° about z, the root not turned.
    let a = 5f64.to_radians();
    assert!(close(sub(m.positions[0][5], m.positions[0][4]), [-a.sin() * 2.0 * s, a.cos() * 2.0 * s, 0.0]));
    assert!((m.frame_time - 1.0 / 120.0).abs() < 1e-12);
}
