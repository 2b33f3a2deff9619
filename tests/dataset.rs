//! The dataset builder and loader on a few real takes plus broken inputs.

// Native only: the browser suite is tests/browser/main.rs.
#![cfg(not(target_arch = "wasm32"))]

mod common;
use salad::data::builder::build;
use salad::data::captions::CaptionParts;
use salad::data::loader::{label_of, load_labels, load_split};
use salad::data::sources::{all_clips, ClipLabel, SourceClip};
use std::path::{Path, PathBuf};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("salad-dataset-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn some_takes() -> Vec<SourceClip> {
    let all = all_clips(&common::shared_dir()).unwrap();
    // Every source and rig: Bandai Namco, CMU BVH (MotionBuilder rig), CMU ASF/AMC, CMU on the
    // iClone rig, and HDM05 (ASF/AMC, short clips).
    let pick = [
        "dataset-2_walk_normal_00",
        "dataset-2_wave-left-hand_normal_00",
        "dataset-1_bow_",
        "cmu_07_0",
        "cmu_02_05",
        "cmu_06_02",
        "HDM_bd_squat1Reps_00",
        "HDM_bd_kickLFront1Reps_00",
    ];
    pick.iter().flat_map(|p| all.iter().filter(|c| c.take.contains(p)).take(6).cloned().collect::<Vec<_>>()).collect()
}

fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = vec![];
    for sub in ["", "new_joints", "new_joint_vecs", "texts"] {
        let d = dir.join(sub);
        let mut names: Vec<_> = std::fs::read_dir(&d)
            .unwrap()
            .filter_map(|e| e.ok())
            .filter(|e| e.path().is_file())
            .map(|e| e.path())
            .collect();
        names.sort();
        for p in names {
            out.push((p.strip_prefix(dir).unwrap().display().to_string(), std::fs::read(&p).unwrap()));
        }
    }
    out
}

#[test]
fn builds_deterministically_and_reports_bad_takes() {
    let Some(_) = common::shared_data() else { return };
    let mut takes = some_takes();
    assert!(takes.len() >= 20);
    // A malformed BVH, an unknown skeleton, a clip that is too short, a missing file.
    let junk = tmp("junk");
    std::fs::write(junk.join("bad.bvh"), "HIERARCHY\nROOT x\n{ nonsense").unwrap();
    std::fs::write(junk.join("alien.bvh"), "HIERARCHY\nROOT a\n{\n OFFSET 0 0 0\n CHANNELS 3 Xposition Yposition Zposition\n End Site\n {\n  OFFSET 0 1 0\n }\n}\nMOTION\nFrames: 2\nFrame Time: 0.1\n0 0 0\n0 0 0\n").unwrap();
    let label = ClipLabel::Cmu { description: "walk".into(), sentences: vec![] };
    for (take, file) in [("bad", "bad.bvh"), ("alien", "alien.bvh"), ("missing", "missing.bvh")] {
        takes.push(SourceClip {
            take: take.into(),
            path: junk.join(file),
            asf: None,
            fps: None,
            label: label.clone(),
            trim_end: 0.0,
        });
    }
    let mut short = takes[0].clone();
    short.take = "short".into();
    short.trim_end = 1e9;
    takes.push(short);

    let (a, b) = (tmp("a"), tmp("b"));
    let sa = build(&takes, &a, CaptionParts::builtin(), |_, _, _| {}).unwrap();
    let sb = build(&takes, &b, CaptionParts::builtin(), |_, _, _| {}).unwrap();
    println!("{sa}");
    assert_eq!(sa.errors.len(), 4, "{:?}", sa.errors);
    for needle in ["bad.bvh", "alien.bvh", "missing.bvh", "shorter than the minimum"] {
        assert!(sa.errors.iter().any(|e| e.contains(needle)), "no error mentions {needle}: {:?}", sa.errors);
    }
    assert!(sa.errors.iter().any(|e| e.contains("unknown skeleton")));
    assert_eq!(files(&a), files(&b), "same input, same files");
    assert_eq!(sb.clips, sa.clips);
    assert_eq!(sa.clips % 2, 0, "every clip has its mirror");
    for source in ["bandai-namco", "cmu", "hdm05"] {
        assert!(
            sa.clips_per_source.get(source).is_some_and(|&n| n > 0),
            "no {source} clips: {:?}",
            sa.clips_per_source
        );
    }
    assert!(sa.padded > 0, "HDM05's short squats are padded");
    assert!(
        sa.clips_per_label.contains_key("hdm05:kickRFront1Reps"),
        "a mirrored left kick is a right kick: {:?}",
        sa.clips_per_label.keys()
    );

    // Splits: a take, its windows and mirrors stay together.
    let take_of = |l: &str| {
        let l = l.strip_prefix('M').unwrap_or(l);
        match l.rsplit_once("_w") {
            Some((t, k)) if k.chars().all(|c| c.is_ascii_digit()) => t.to_string(),
            _ => l.to_string(),
        }
    };
    let names = |s: &str| {
        std::fs::read_to_string(a.join(format!("{s}.txt")))
            .unwrap()
            .lines()
            .map(take_of)
            .collect::<std::collections::BTreeSet<_>>()
    };
    let (train, val, test) = (names("train"), names("val"), names("test"));
    assert!(train.is_disjoint(&test) && train.is_disjoint(&val) && val.is_disjoint(&test));

    // The loader reads it back; captions of mirrors swap left and right.
    let d = load_split(&a, "all", 1).unwrap();
    assert_eq!(d.clips.len(), sa.clips);
    let wave = d.clips.iter().find(|c| c.name.starts_with("bn2_wave-left-hand")).unwrap();
    let mirrored = d.clips.iter().find(|c| c.name == format!("M{}", wave.name)).unwrap();
    assert!(wave.captions.iter().all(|c| c.caption.contains("left")));
    assert!(mirrored.captions.iter().all(|c| c.caption.contains("right") && !c.caption.contains("left")));
    // Content labels for the label classifier, mirrored like the captions.
    let labels = load_labels(&a).unwrap();
    assert_eq!(labels.len(), sa.clips);
    assert_eq!(label_of(&labels, &wave.name), Some("wave-left-hand"));
    assert_eq!(label_of(&labels, &mirrored.name), Some("wave-right-hand"));

    // Damaged files are errors that name the file.
    let victim = a.join("new_joint_vecs").join(format!("{}.npy", wave.name));
    let mut bytes = std::fs::read(&victim).unwrap();
    let n = bytes.len();
    bytes[n - 4..].copy_from_slice(&f32::NAN.to_le_bytes());
    std::fs::write(&victim, &bytes).unwrap();
    let e = load_split(&a, "all", 1).unwrap_err().to_string();
    assert!(e.contains(&wave.name) && e.contains("NaN"), "{e}");
    std::fs::remove_file(&victim).unwrap();
    let e = load_split(&a, "all", 1).unwrap_err().to_string();
    assert!(e.contains(&wave.name), "{e}");
    for d in [a, b, junk] {
        std::fs::remove_dir_all(d).unwrap();
    }
}

#[test]
fn a_take_that_begins_with_its_rest_pose_loses_that_frame() {
    let Some(_) = common::shared_data() else { return };
    // cmu-mocap's 74_04 stores one frame with every rotation at zero, turned 180° from
    // the take, before the motion: kept, it gave the VAE an input 166 σ out.
    let take = all_clips(&common::shared_dir())
        .unwrap()
        .into_iter()
        .find(|c| c.take == "cmu_74_04")
        .expect("cmu_74_04 in the shared data");
    let poses = salad::data::convert::convert_clip(&take).unwrap();
    let step = |t: usize| {
        poses[t]
            .iter()
            .zip(&poses[t + 1])
            .map(|(a, b)| (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>().sqrt())
            .fold(0.0, f64::max)
    };
    // At 20 fps a joint of this step-and-kick moves at most ~0.3 m a frame; the flip moved one 1 m and more.
    let first = step(0);
    assert!(first < 0.3, "the first frame jumps {first:.2} m to the next");
}

/// The families of the paraphrase test set on the dataset that `tests/run.sh` builds
/// (`salad build-dataset`, into data/mocap): every family has real clips, and where it
/// has ten or more, at least 80 % of them pass its checks.
#[test]
fn every_action_family_has_real_clips_that_pass_its_checks() {
    use salad::evaluation::families::{measures, parse_families, BUILTIN_FAMILIES};
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../data/mocap");
    if !root.join("labels.tsv").exists() {
        assert!(std::env::var_os("CI").is_none(), "CI must build {} first (tests/run.sh does)", root.display());
        println!("skipped: no dataset in {} (run `salad build-dataset`)", root.display());
        return;
    }
    let set = load_split(&root, "all", 1).unwrap();
    let labels = load_labels(&root).unwrap();
    let real: Vec<_> = set
        .clips
        .iter()
        .map(|c| {
            (
                c.name.clone(),
                label_of(&labels, &c.name).unwrap_or("").to_string(),
                measures(&salad::motion::recover_from_ric(&c.features, 22), 20.0),
            )
        })
        .collect();
    for f in parse_families(BUILTIN_FAMILIES).unwrap() {
        let mine: Vec<_> = real.iter().filter(|(n, l, _)| f.contains(n, l)).collect();
        assert!(!mine.is_empty(), "family {:?} has no real clips", f.name);
        let pass = mine.iter().filter(|(_, _, m)| f.passes(m)).count() as f64 / mine.len() as f64;
        if mine.len() >= 10 {
            assert!(pass >= 0.8, "family {:?}: {:.0} % of {} real clips pass", f.name, 100.0 * pass, mine.len());
        }
    }
}

/// The page test's BVH is the synthetic tree's iClone file as its generator writes it,
/// written to `target/tmp/page-bvh/` for the page's end-to-end test (which runs after
/// the native tests).
#[test]
fn writes_the_page_tests_bvh() {
    let (rel, out) = common::mocap_tree::PAGE_BVH;
    let path = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join(out);
    let bytes = common::mocap_tree::files().into_iter().find(|(r, _)| r == rel).expect("the file in the tree").1;
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    std::fs::write(&path, &bytes).unwrap();
    assert_eq!(std::fs::read(&path).unwrap(), bytes, "{} as written", path.display());
}

/// The whole builder on the synthetic tree: every source and rig, the short clip padded,
/// KIT-ML sentences kept verbatim, mirrors, deterministic files, the loader reading back.
#[test]
fn builds_the_fixture_tree() {
    let takes = all_clips(&common::mocap_tree::dir()).unwrap();
    assert_eq!(takes.len(), 11, "{:?}", takes.iter().map(|t| &t.take).collect::<Vec<_>>());
    let (a, b) = (tmp("tree-a"), tmp("tree-b"));
    let sa = build(&takes, &a, CaptionParts::builtin(), |_, _, _| {}).unwrap();
    build(&takes, &b, CaptionParts::builtin(), |_, _, _| {}).unwrap();
    assert!(sa.errors.is_empty(), "{:?}", sa.errors);
    assert_eq!(files(&a), files(&b), "same input, same files");
    assert_eq!(sa.clips % 2, 0, "every clip has its mirror");
    for (source, n) in [("bandai-namco", 4), ("cmu", 5), ("hdm05", 2)] {
        assert!(sa.clips_per_source.get(source).is_some_and(|&k| k >= 2 * n), "{source}: {:?}", sa.clips_per_source);
    }
    assert_eq!(sa.padded, 2, "the 1.2 s squat and its mirror are padded");
    assert!(sa.clips_per_label.contains_key("hdm05:kickRFront1Reps"), "{:?}", sa.clips_per_label.keys());
    let d = load_split(&a, "all", 1).unwrap();
    assert_eq!(d.clips.len(), sa.clips);
    let kit = d.clips.iter().find(|c| c.name.contains("90_01") && !c.name.starts_with('M')).unwrap();
    let captions: Vec<&str> = kit.captions.iter().map(|c| c.caption.as_str()).collect();
    assert!(captions.iter().any(|c| c.eq_ignore_ascii_case("a person walks forward.")), "{captions:?}");
    for c in &d.clips {
        assert!(c.features.frames() >= 40 && c.features.data.iter().all(|v| v.is_finite()), "{}", c.name);
    }
    for d in [a, b] {
        std::fs::remove_dir_all(d).unwrap();
    }
}
