//! Golden tests of the motion representation against HumanML3D's own files
//! (`../shared/data/humanml3d-reference`): clip 012314's features and the
//! joint positions the official code recovered from them.

// Native only: the browser suite is tests/browser/main.rs.
#![cfg(not(target_arch = "wasm32"))]

mod common;
use salad::data::npy;
use salad::motion::features::{extract_features, Layout};
use salad::motion::{recover_from_ric, Features};
use salad::HUMANML3D;

fn reference(name: &str) -> npy::Array {
    npy::read(&common::shared_dir().join("humanml3d-reference").join(name)).expect("reference file")
}

fn joints_of(a: &npy::Array) -> Vec<Vec<[f64; 3]>> {
    a.data.chunks(22 * 3).map(|f| f.chunks(3).map(|c| [c[0] as f64, c[1] as f64, c[2] as f64]).collect()).collect()
}

#[test]
fn recover_from_ric_reproduces_official_joints() {
    let Some(_) = common::shared_data() else { return };
    let vecs = reference("new_joint_vecs_012314.npy");
    let joints = reference("new_joints_012314.npy");
    assert_eq!(vecs.shape, vec![170, 263]);
    assert_eq!(joints.shape, vec![170, 22, 3]);
    let f = Features { dim: 263, data: vecs.data };
    let rec = recover_from_ric(&f, 22);
    let want = joints_of(&joints);
    let mut max_err = 0f64;
    for (a, b) in rec.iter().zip(&want) {
        for (p, q) in a.iter().zip(b) {
            for k in 0..3 {
                max_err = max_err.max((p[k] - q[k]).abs());
            }
        }
    }
    println!("max |recovered - official| = {max_err:.2e} m");
    assert!(max_err < 1e-4, "max error {max_err}");
}

#[test]
fn target_bones_match_reference() {
    let Some(_) = common::shared_data() else { return };
    let joints = joints_of(&reference("new_joints_012314.npy"));
    let parents = HUMANML3D.parents();
    for (j, p) in parents.iter().enumerate().skip(1) {
        let p = p.unwrap();
        let d: f64 = (0..3).map(|k| (joints[0][j][k] - joints[0][p][k]).powi(2)).sum::<f64>().sqrt();
        assert!((d - HUMANML3D.target_bone_lengths[j]).abs() < 2e-5, "bone {j}: {d}");
    }
}

/// Extracting features from the official joints reproduces the official
/// features.
///
/// The official features came from 171 frames of positions; the fixture holds
/// the 170 recovered from them, so the last raw frame is missing. That only
/// matters through the facing direction, which the IK smooths with a Gaussian
/// of σ = 20 frames ('nearest' edges): frames within ~3σ of the end see a
/// different tail. Hence two checks:
/// - frames 0..=100 (68 or more frames before the end): root, ric and local
///   velocity within 2e-5 (float32 rounding of the recovered joints, ~1e-6 m,
///   carried through the rotations), 6D rotations within 5e-5 (IK normalises
///   bone vectors of 0.06-0.4 m, which amplifies the rounding);
/// - every frame: foot contacts identical (they do not depend on facing).
#[test]
fn extract_features_reproduces_official_features() {
    let Some(_) = common::shared_data() else { return };
    let vecs = reference("new_joint_vecs_012314.npy");
    let joints = joints_of(&reference("new_joints_012314.npy"));
    let canonical = salad::motion::features::canonicalize(&HUMANML3D, &joints);
    let mine = extract_features(&HUMANML3D, &canonical, 0.002);
    assert_eq!(mine.frames(), 169);
    let l = Layout::new(22);
    let err = |t: usize, r: std::ops::Range<usize>| {
        r.map(|k| (mine.row(t)[k] - vecs.data[t * 263 + k]).abs()).fold(0f32, f32::max)
    };
    for (name, r, tol) in
        [("root", l.root(), 2e-5), ("ric", l.ric(), 2e-5), ("rot", l.rot(), 5e-5), ("vel", l.vel(), 2e-5)]
    {
        let max_err = (0..=100).map(|t| err(t, r.clone())).fold(0f32, f32::max);
        let tail = (101..169).map(|t| err(t, r.clone())).fold(0f32, f32::max);
        println!("{name:5} frames 0-100 max error {max_err:.2e} (tolerance {tol:.0e}); frames 101-168 {tail:.2e}");
        assert!(max_err < tol, "{name}: {max_err}");
    }
    for t in 0..169 {
        assert_eq!(&mine.row(t)[l.contact()], &vecs.data[t * 263..(t + 1) * 263][l.contact()], "contacts of frame {t}");
    }
}

/// Canonicalising already-canonical joints changes nothing: the clip stays on
/// the floor, at the origin, facing +Z.
#[test]
fn canonicalize_is_idempotent_on_official_joints() {
    let Some(_) = common::shared_data() else { return };
    let joints = joints_of(&reference("new_joints_012314.npy"));
    let c = salad::motion::features::canonicalize(&HUMANML3D, &joints);
    let max = c
        .iter()
        .zip(&joints)
        .flat_map(|(a, b)| a.iter().zip(b))
        .flat_map(|(p, q)| (0..3).map(move |k| (p[k] - q[k]).abs()))
        .fold(0f64, f64::max);
    assert!(max < 1e-5, "{max}");
}
