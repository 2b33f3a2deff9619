//! The BVH reader (crate/src/bvh/parse.rs) against `bvh_anim`, the crate it
//! replaced, on files of every BVH rig in `../shared/data` and in the synthetic
//! tree of `tests/common/mocap_tree.rs`: the same joints, offsets, channels, end sites
//! and values, so the dataset reads as before.

#![cfg(not(target_arch = "wasm32"))]

mod common;
use salad::bvh::{gunzip_if_compressed, parse};
use std::path::{Path, PathBuf};

fn channel(c: bvh_anim::ChannelType) -> parse::Channel {
    use bvh_anim::ChannelType::*;
    let (rotation, axis) = match c {
        RotationX => (true, 0),
        RotationY => (true, 1),
        RotationZ => (true, 2),
        PositionX => (false, 0),
        PositionY => (false, 1),
        PositionZ => (false, 2),
    };
    parse::Channel { rotation, axis }
}

/// Our parser and bvh_anim read `path` alike: joints, offsets, channels, end sites, frames.
fn same_as_bvh_anim(path: &Path) {
    let bytes = gunzip_if_compressed(&std::fs::read(path).unwrap()).unwrap().into_owned();
    let ours = parse::parse(std::str::from_utf8(&bytes).unwrap()).unwrap();
    let theirs = bvh_anim::from_bytes(&bytes).unwrap();
    let name = path.display();
    let joints: Vec<_> = theirs.joints().collect();
    assert_eq!(ours.joints.len(), joints.len(), "{name}: joints");
    for (a, b) in ours.joints.iter().zip(&joints) {
        let b = b.data();
        assert_eq!(a.name, b.name().to_string(), "{name}");
        assert_eq!(a.parent, b.parent_index(), "{name}: parent of {}", a.name);
        let o = b.offset();
        assert_eq!(a.offset, [o.x as f64, o.y as f64, o.z as f64], "{name}: offset of {}", a.name);
        let chans: Vec<_> = b.channels().iter().map(|c| channel(c.channel_type())).collect();
        assert_eq!(a.channels, chans, "{name}: channels of {}", a.name);
        assert_eq!(a.end, b.end_site().map(|e| [e.x as f64, e.y as f64, e.z as f64]), "{name}: end site");
    }
    let frames: Vec<Vec<f32>> = theirs.frames().map(|f| f.as_slice().to_vec()).collect();
    assert_eq!(ours.frames, frames, "{name}: frame values");
    // bvh_anim kept whole nanoseconds.
    assert!((ours.frame_time - theirs.frame_time().as_secs_f64()).abs() < 1e-9, "{name}: frame time");
}

/// Up to `per_dir` BVH files of each folder of a shared-data tree, spread over the folder.
fn bvh_files(root: &Path, per_dir: usize) -> Vec<PathBuf> {
    let mut out = vec![];
    for dir in ["bandai-namco/dataset-1/data", "bandai-namco/dataset-2/data", "cmu/bvh", "cmu/iclone-bvh"] {
        let d = root.join(dir);
        let mut files: Vec<_> = std::fs::read_dir(&d)
            .unwrap_or_else(|e| panic!("{}: {e}", d.display()))
            .map(|e| e.unwrap().path())
            .filter(|p| p.to_string_lossy().contains(".bvh"))
            .collect();
        files.sort();
        out.extend(files.iter().step_by((files.len() / per_dir).max(1)).take(per_dir).cloned());
    }
    out
}

#[test]
fn reads_the_fixture_tree_as_bvh_anim_does() {
    let files = bvh_files(&common::mocap_tree::dir(), 5);
    assert_eq!(files.len(), 8);
    files.iter().for_each(|p| same_as_bvh_anim(p));
}

#[test]
fn reads_the_shared_files_as_bvh_anim_did() {
    let Some(root) = common::shared_data() else { return };
    let files = bvh_files(&root, 5);
    assert!(files.len() >= 16, "read {} files", files.len());
    files.iter().for_each(|p| same_as_bvh_anim(p));
}

#[test]
fn malformed_files_name_the_line() {
    let good = "HIERARCHY\nROOT hip\n{\n  OFFSET 0 0 0\n  CHANNELS 3 Xposition Yposition Zposition\n  End Site\n  {\n    OFFSET 0 1 0\n  }\n}\nMOTION\nFrames: 2\nFrame Time: 0.05\n1 2 3\n4 5 6\n";
    assert_eq!(parse::parse(good).unwrap().frames, vec![vec![1.0, 2.0, 3.0], vec![4.0, 5.0, 6.0]]);
    for (bad, says) in [
        (good.replace("HIERARCHY", "HIERARCH"), "line 1: expected HIERARCHY"),
        (good.replace("OFFSET 0 0 0", "OFFSET 0 zero 0"), "line 4: an OFFSET value must be a number"),
        (good.replace("Yposition", "Yturn"), "line 5: unknown channel \"Yturn\""),
        (good.replace("4 5 6", "4 5"), "line 15: 2 values, the hierarchy has 3 channels"),
        (good.replace("4 5 6", "4 5 x"), "line 15: a value that is not a number"),
        (good.replace("Frames: 2", "Frames: 3"), "Frames: says 3, the file has 2 frame lines"),
        (good.replace("0.05", "0"), "line 13: the frame time must be positive"),
        (good[..good.find("End Site").unwrap()].to_string(), "the file ends where JOINT, End Site or }"),
        ("HIERARCHY\nMOTION\n".to_string(), "no ROOT joint"),
    ] {
        let e = parse::parse(&bad).unwrap_err().to_string();
        assert!(e.contains(says), "{says:?} not in {e:?}");
    }
}
