//! Every reader of outside bytes, fed real and fixture files that proptest
//! truncates, overwrites, splices and salts with tokens of their own formats:
//! each must return an error or a value that holds together, never panic.
//! `PROPTEST_CASES` sets the cases per reader (64 by default, as CI runs it).

// Native only: the browser suite is tests/browser/main.rs.
#![cfg(not(target_arch = "wasm32"))]

use proptest::prelude::*;
use proptest::sample::Index;
use salad::data::{amc, captions, npy};
use std::path::{Path, PathBuf};

mod common;
use common::{optional, shared_file};

/// Words of the formats read here, and numbers at the edges of what parses.
const TOKENS: &[&str] = &[
    "nan",
    "inf",
    "-inf",
    "1e39",
    "-1e308",
    "0",
    "-0",
    "4294967296",
    "99999999999999999999",
    "{",
    "}",
    "JOINT",
    "ROOT",
    "End Site",
    "CHANNELS 7",
    "CHANNELS 0",
    "Frames: 0",
    "Frames: 100000000",
    "Frame Time: 0",
    "OFFSET",
    "\n",
    "\t",
    "#",
    "é",
    ":root",
    ":bonedata",
    ":hierarchy",
    "begin",
    "end",
    "dof rx rx rx",
    "order",
    "axis",
    "\"",
    "[",
    "]",
    ":",
    ",",
    "null",
    "\u{0}",
    "\r\n",
];

#[derive(Debug, Clone)]
enum Edit {
    Truncate(Index),
    Overwrite(Index, u8),
    Insert(Index, usize),
    /// Copy `len` bytes from one place of the file to another.
    Splice {
        from: Index,
        len: usize,
        to: Index,
    },
    Remove(Index, usize),
    /// Replace one whitespace-separated word by a token.
    Word(Index, usize),
}

fn edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        any::<Index>().prop_map(Edit::Truncate),
        (any::<Index>(), any::<u8>()).prop_map(|(i, b)| Edit::Overwrite(i, b)),
        (any::<Index>(), 0..TOKENS.len()).prop_map(|(i, t)| Edit::Insert(i, t)),
        (any::<Index>(), 1usize..400, any::<Index>()).prop_map(|(from, len, to)| Edit::Splice { from, len, to }),
        (any::<Index>(), 1usize..200).prop_map(|(i, n)| Edit::Remove(i, n)),
        (any::<Index>(), 0..TOKENS.len()).prop_map(|(i, t)| Edit::Word(i, t)),
    ]
}

fn apply(bytes: &[u8], edits: &[Edit]) -> Vec<u8> {
    let mut b = bytes.to_vec();
    for e in edits {
        let at = |i: &Index, b: &Vec<u8>| if b.is_empty() { 0 } else { i.index(b.len() + 1) };
        match e {
            Edit::Truncate(i) => b.truncate(at(i, &b)),
            Edit::Overwrite(i, v) if !b.is_empty() => {
                let k = i.index(b.len());
                b[k] = *v;
            }
            Edit::Overwrite(..) => {}
            Edit::Insert(i, t) => {
                let k = at(i, &b);
                b.splice(k..k, TOKENS[*t].bytes());
            }
            Edit::Splice { from, len, to } if !b.is_empty() => {
                let s = from.index(b.len());
                let piece = b[s..(s + len).min(b.len())].to_vec();
                let k = at(to, &b);
                b.splice(k..k, piece);
            }
            Edit::Splice { .. } => {}
            Edit::Remove(i, n) => {
                let k = at(i, &b);
                b.drain(k..(k + n).min(b.len()));
            }
            Edit::Word(i, t) => {
                let words = word_spans(&b);
                if !words.is_empty() {
                    let (s, e) = words[i.index(words.len())];
                    b.splice(s..e, TOKENS[*t].bytes());
                }
            }
        }
    }
    b
}

/// Byte ranges of the whitespace-separated words of `b`.
fn word_spans(b: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut start = None;
    for (i, c) in b.iter().enumerate() {
        match (c.is_ascii_whitespace(), start) {
            (false, None) => start = Some(i),
            (true, Some(s)) => {
                out.push((s, i));
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        out.push((s, b.len()));
    }
    out
}

fn edits() -> impl Strategy<Value = Vec<Edit>> {
    prop::collection::vec(edit(), 1..5)
}

fn config() -> ProptestConfig {
    // No regression files in the source tree: a failure prints its minimal input.
    ProptestConfig { failure_persistence: None, ..ProptestConfig::default() }
}

/// A motion read from outside bytes holds together: one parent entry per node,
/// parents before children, and finite positions in every frame.
fn holds_together(m: &salad::bvh::BvhMotion) {
    assert_eq!(m.names.len(), m.parents.len());
    assert!(m.parents.iter().enumerate().all(|(i, p)| p.is_none_or(|p| p < i)));
    assert!(m.frame_time > 0.0 && m.frame_time.is_finite());
    for frame in &m.positions {
        assert_eq!(frame.len(), m.names.len());
        assert!(frame.iter().flatten().all(|v| v.is_finite()));
    }
}

/// The ASF/AMC fixture, read once.
fn fixtures() -> (Vec<u8>, Vec<u8>) {
    static FILES: std::sync::OnceLock<(Vec<u8>, Vec<u8>)> = std::sync::OnceLock::new();
    FILES.get_or_init(|| (fixture("tiny.asf"), fixture("tiny.amc"))).clone()
}

fn fixture(name: &str) -> Vec<u8> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/mocap").join(name);
    std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// BVH seeds, made once: the project's own export of a short motion (the rest pose
/// sliding forward), the synthetic tree's Bandai Namco file (gzip, six channels a
/// joint) and iClone file (as text), and a real Bandai Namco file when the shared
/// data is here.
fn bvh_seeds() -> &'static [Vec<u8>] {
    static SEEDS: std::sync::OnceLock<Vec<Vec<u8>>> = std::sync::OnceLock::new();
    SEEDS.get_or_init(make_bvh_seeds)
}

fn make_bvh_seeds() -> Vec<Vec<u8>> {
    let skel = &salad::HUMANML3D;
    let (parents, offsets) = (skel.parents(), skel.target_offsets());
    let poses: Vec<Vec<[f64; 3]>> = (0..6)
        .map(|f| {
            let mut p = vec![[0.0, 0.9, 0.05 * f as f64]; parents.len()];
            for j in 1..p.len() {
                let q = p[parents[j].unwrap()];
                p[j] = [q[0] + offsets[j][0], q[1] + offsets[j][1], q[2] + offsets[j][2]];
            }
            p
        })
        .collect();
    let mut seeds = vec![salad::bvh::write_bvh(&salad::HUMANML3D, &poses, 20.0).unwrap().into_bytes()];
    let tree = common::mocap_tree::dir();
    seeds.push(std::fs::read(tree.join("bandai-namco/dataset-1/data/dataset-1_walk_normal_901.bvh.gz")).unwrap());
    let cc = std::fs::read(tree.join("cmu/iclone-bvh/92_91.bvh.gz")).unwrap();
    seeds.push(salad::bvh::gunzip_if_compressed(&cc).unwrap().into_owned());
    if let Some(p) = shared_file("bandai-namco/dataset-1/data/dataset-1_bow_active_001.bvh.gz") {
        seeds.push(std::fs::read(p).unwrap());
    }
    seeds
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn bvh_files(seed in any::<Index>(), e in edits()) {
        let seeds = bvh_seeds();
        let bytes = apply(&seeds[seed.index(seeds.len())], &e);
        if let Ok(m) = salad::bvh::read_bytes(&bytes) {
            holds_together(&m);
        }
    }

    #[test]
    fn asf_amc_files(which in 0..2usize, e in edits()) {
        let (asf, amc) = fixtures();
        let (asf, amc) = if which == 0 { (apply(&asf, &e), amc) } else { (asf, apply(&amc, &e)) };
        if let Ok(m) = amc::read_bytes(&asf, &amc, 120.0, ("tiny.asf", "tiny.amc")) {
            holds_together(&m);
        }
    }

    #[test]
    fn npy_files(e in edits()) {
        let good = npy::to_bytes(&[3, 4], &(0..12).map(|v| v as f32).collect::<Vec<_>>());
        if let Ok(a) = npy::read_bytes(&apply(&good, &e)) {
            prop_assert_eq!(a.shape.iter().product::<usize>(), a.data.len());
        }
    }

    #[test]
    fn caption_lines_and_parts(e in edits()) {
        let line = b"a person walks forward.#a/DET person/NOUN walk/VERB forward/ADV#0.0#0.0";
        if let Ok(c) = captions::parse_humanml3d_line(&String::from_utf8_lossy(&apply(line, &e))) {
            prop_assert!(!c.caption.is_empty() && c.start.is_finite() && c.end.is_finite());
        }
        let parts = include_str!("../crate/data/captions.toml");
        let _ = captions::CaptionParts::from_toml(&String::from_utf8_lossy(&apply(parts.as_bytes(), &e)));
        let families = salad::evaluation::families::BUILTIN_FAMILIES;
        let _ = salad::evaluation::families::parse_families(&String::from_utf8_lossy(&apply(families.as_bytes(), &e)));
    }

    #[test]
    fn bundle_manifests(e in edits()) {
        let files: std::collections::BTreeMap<String, Vec<u8>> =
            [("vae.safetensors".to_string(), vec![1u8; 64]), ("Mean.npy".to_string(), vec![2u8; 16])].into();
        let m = salad::pipeline::bundle::BundleManifest::describe(&files, "test", salad::pipeline::Limits::default());
        let json = apply(&serde_json::to_vec_pretty(&m).unwrap(), &e);
        if let Ok(m) = salad::pipeline::bundle::BundleManifest::from_json(&json) {
            for (name, bytes) in &files {
                let _ = m.verify_size(name, bytes);
                let _ = m.verify(name, bytes);
            }
        }
    }
}

/// Weights files: a small VAE and denoiser of random weights, damaged.
mod weights {
    use super::*;
    use burn::tensor::{DType, Device};

    fn files() -> &'static (Vec<u8>, Vec<u8>) {
        static FILES: std::sync::OnceLock<(Vec<u8>, Vec<u8>)> = std::sync::OnceLock::new();
        FILES.get_or_init(|| {
            let dev = Device::flex();
            let vae = salad::vae::Vae::new(&salad::vae::VaeConfig::web(), &dev).unwrap();
            let cfg = salad::denoiser::DenoiserConfig::preset("small").unwrap();
            let den = cfg.init(&dev).unwrap();
            (vae.to_bytes_as(DType::F16).unwrap(), den.to_bytes_as(&cfg, DType::F16).unwrap())
        })
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: config().cases.min(24), ..config() })]

        #[test]
        fn vae_and_denoiser_weights(e in edits()) {
            let dev = Device::flex();
            let (vae, den) = files();
            let _ = salad::vae::Vae::load_bytes(&apply(vae, &e), &dev);
            let _ = salad::denoiser::Denoiser::load_bytes(&apply(den, &e), &dev);
        }
    }
}

/// Prompts of any characters: the tokenizer returns tokens or an error.
#[test]
fn tokenizer_input() {
    let Some(path) = optional(
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../build/text-encoder/tokenizer.json"),
        "the text encoder (scripts/text-encoder/setup.sh)",
    ) else {
        return;
    };
    let tok = salad::text::TextTokenizer::from_file(&path).unwrap();
    let mut runner = proptest::test_runner::TestRunner::new(config());
    runner
        .run(&(any::<String>(), prop::collection::vec(0..TOKENS.len(), 0..6)), |(s, t)| {
            let prompt = t.iter().fold(s, |p, &i| p + TOKENS[i]);
            if let Ok(tokens) = tok.encode(&prompt) {
                prop_assert!(tokens.ids.iter().all(|&i| (i as usize) < tok.vocab_size()));
            }
            let _ = tok.encode_truncated(&prompt);
            Ok(())
        })
        .unwrap();
}
