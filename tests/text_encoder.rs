//! The text encoder against a numpy BERT (tests/fixtures/text/minilm_reference.json,
//! made by scripts/text-encoder/reference.py), its half-precision weights, the
//! tokenizer's edge cases, and the caption feature cache.
//!
//! Needs build/text-encoder/ from scripts/text-encoder/setup.sh (CI runs it first).

// Native only: the browser suite is tests/browser/main.rs.
#![cfg(not(target_arch = "wasm32"))]

mod common;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use burn::tensor::{Device, Tensor};
use salad::text::safetensors::{SafeTensors, TensorOut};
use salad::text::weights::{self, MANIFEST_FILE, TOKENIZER_FILE, WEIGHTS_F16_FILE, WEIGHTS_F32_FILE};
use salad::text::{
    convert_weights, load_bert, BertConfig, CacheDType, FeatureCache, Manifest, TextEncoder, TextError, MAX_TOKENS,
};
use serde_json::Value;

/// Largest |f16-weights state − f32-weights state| allowed. Measured 2.8e-3 (5e-4 of
/// the largest |state|), sentence-embedding cosine 0.999999; see the f16 test's output.
const F16_MAX_ABS: f32 = 1e-2;
/// Parity with the float64 numpy reference.
const PARITY: f32 = 1e-4;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn weights_dir() -> PathBuf {
    let dir = repo().join(salad::text::DEFAULT_DIR);
    assert!(
        dir.join(WEIGHTS_F32_FILE).exists() && dir.join(TOKENIZER_FILE).exists(),
        "{} has no text encoder: run scripts/text-encoder/setup.sh first",
        dir.display()
    );
    dir
}

fn read(path: &Path) -> Vec<u8> {
    std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The float32 encoder on flex, loaded once for all tests.
fn encoder() -> &'static TextEncoder {
    static ENC: OnceLock<TextEncoder> = OnceLock::new();
    ENC.get_or_init(|| TextEncoder::from_dir(&weights_dir(), &Device::flex()).expect("load the text encoder"))
}

/// The served F16 files, converted once into the test's scratch folder.
fn served_dir() -> &'static (PathBuf, Manifest) {
    static DIR: OnceLock<(PathBuf, Manifest)> = OnceLock::new();
    DIR.get_or_init(|| {
        let out = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("text-encoder-served");
        let manifest = convert_weights(&weights_dir(), &out).expect("convert the weights");
        (out, manifest)
    })
}

fn fixture() -> Value {
    let path = repo().join("tests/fixtures/text/minilm_reference.json");
    serde_json::from_slice(&read(&path)).expect("fixture JSON")
}

fn floats(v: &Value) -> Vec<f32> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap() as f32).collect()
}

fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_into_vec_as::<f32>().unwrap()
}

/// Hidden states `[L][384]` of one text (any text, empty included).
fn states(enc: &TextEncoder, text: &str) -> Vec<Vec<f32>> {
    let tokens = enc.tokenizer().encode_truncated(text).unwrap();
    let h = to_vec(enc.forward(vec![tokens]).unwrap().hidden);
    h.chunks(384).map(|c| c.to_vec()).collect()
}

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

fn check_against_fixture(enc: &TextEncoder) -> f32 {
    let fx = fixture();
    let mut worst = 0f32;
    for s in fx["sentences"].as_array().unwrap() {
        let text = s["text"].as_str().unwrap();
        let tokens = enc.tokenizer().encode_truncated(text).unwrap();
        let want_ids: Vec<u32> = s["ids"].as_array().unwrap().iter().map(|x| x.as_u64().unwrap() as u32).collect();
        assert_eq!(tokens.ids, want_ids, "ids of {text:?}");
        let want_words: Vec<Option<u32>> =
            s["word_ids"].as_array().unwrap().iter().map(|x| x.as_u64().map(|w| w as u32)).collect();
        assert_eq!(tokens.word_ids, want_words, "word ids of {text:?}");
        let h = states(enc, text);
        let head: Vec<f32> = h.iter().flat_map(|t| t[..8].to_vec()).collect();
        let want_head: Vec<f32> = s["head"].as_array().unwrap().iter().flat_map(floats).collect();
        let norm: Vec<f32> = h.iter().map(|t| t.iter().map(|x| x * x).sum::<f32>().sqrt()).collect();
        let sum: Vec<f32> = h.iter().map(|t| t.iter().sum::<f32>()).collect();
        let d = [max_diff(&head, &want_head), max_diff(&norm, &floats(&s["norm"])), max_diff(&sum, &floats(&s["sum"]))];
        let mut d = d.iter().copied().fold(0.0, f32::max);
        if let Some(full) = s.get("full") {
            let want: Vec<f32> = full.as_array().unwrap().iter().flat_map(floats).collect();
            d = d.max(max_diff(&h.concat(), &want));
        }
        println!("{text:?}: max |rust - numpy| = {d:.2e}");
        worst = worst.max(d);
    }
    worst
}

#[test]
fn hidden_states_match_numpy_reference_on_flex() {
    let Some(_) = common::text_encoder() else { return };
    let worst = check_against_fixture(encoder());
    println!("flex: worst |rust - numpy| = {worst:.2e}");
    assert!(worst < PARITY, "worst difference {worst} ≥ {PARITY}");
}

#[test]
#[allow(deprecated)]
fn hidden_states_match_numpy_reference_on_ndarray() {
    let Some(_) = common::text_encoder() else { return };
    let enc = TextEncoder::from_dir(&weights_dir(), &Device::ndarray()).unwrap();
    let worst = check_against_fixture(&enc);
    println!("ndarray: worst |rust - numpy| = {worst:.2e}");
    assert!(worst < PARITY, "worst difference {worst} ≥ {PARITY}");
}

#[test]
fn batched_prompts_equal_single_prompts() {
    let Some(_) = common::text_encoder() else { return };
    let enc = encoder();
    let prompts = [
        "a person walks forward and then turns around.",
        "a man jumps.",
        "someone strolls ahead, then spins back around.",
    ];
    let out = enc.encode_batch(&prompts).unwrap();
    assert_eq!(out.lengths(), vec![11, 6, 12]);
    let [b, l, h] = out.hidden.dims();
    assert_eq!([b, l, h], [3, 12, 384]);
    let mask: Vec<bool> = out.mask.clone().into_data().try_into_vec_as().unwrap();
    assert_eq!(mask.iter().filter(|&&m| m).count(), 11 + 6 + 12);
    let all = to_vec(out.hidden);
    for (i, p) in prompts.iter().enumerate() {
        let alone = states(enc, p).concat();
        let n = alone.len();
        let d = max_diff(&all[i * l * h..i * l * h + n], &alone);
        assert!(d < 1e-4, "{p:?}: batched vs alone {d}");
    }
}

#[test]
fn sentence_embeddings_rank_paraphrase_above_unrelated() {
    let Some(_) = common::text_encoder() else { return };
    let enc = encoder();
    let fx = fixture();
    let texts: Vec<&str> = fx["sentences"].as_array().unwrap().iter().map(|s| s["text"].as_str().unwrap()).collect();
    let emb: Vec<Vec<f32>> = texts[..3].iter().map(|t| enc.sentence_embedding(t).unwrap()).collect();
    let cos = |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f32>();
    let (para, unrelated) = (cos(&emb[0], &emb[1]), cos(&emb[0], &emb[2]));
    println!("cos(paraphrase) = {para:.4}, cos(unrelated) = {unrelated:.4}");
    assert!(para > unrelated + 0.3, "paraphrase {para} vs unrelated {unrelated}");
    for i in 0..3 {
        let norm = emb[i].iter().map(|x| x * x).sum::<f32>().sqrt();
        assert!((norm - 1.0).abs() < 1e-5);
        let d = max_diff(&emb[i][..8], &floats(&fx["sentences"][i]["sentence_head"]));
        assert!(d < PARITY, "sentence {i}: embedding differs by {d}");
        for j in 0..3 {
            let want = fx["cosine"][i][j].as_f64().unwrap() as f32;
            assert!((cos(&emb[i], &emb[j]) - want).abs() < PARITY);
        }
    }
}

#[test]
fn half_precision_weights_stay_close_to_float32() {
    let Some(_) = common::text_encoder() else { return };
    let (dir, manifest) = served_dir();
    let f16_size = std::fs::metadata(dir.join(WEIGHTS_F16_FILE)).unwrap().len();
    let f32_size = std::fs::metadata(weights_dir().join(WEIGHTS_F32_FILE)).unwrap().len();
    println!(
        "weights: float32 {f32_size} bytes, float16 {f16_size} bytes; tokenizer {} bytes",
        manifest.tokenizer.bytes
    );
    assert_eq!(manifest.weights.bytes, f16_size);
    assert_eq!((manifest.dtype.as_str(), manifest.max_tokens), ("F16", MAX_TOKENS));
    assert!(f16_size < f32_size / 2 + 1_000_000);
    // The served set loads through the manifest (checksums verified) ...
    let half = TextEncoder::from_dir(dir, &Device::flex()).unwrap();
    assert_eq!(half.weights_sha256(), manifest.weights.sha256);
    let full = encoder();
    let (mut worst, mut worst_rel, mut worst_cos) = (0f32, 0f32, 1f32);
    for text in [
        "a person walks forward and then turns around.",
        "A Man JUMPS up and down!",
        "",
        "the stock market fell sharply on tuesday.",
    ] {
        let (a, b) = (states(full, text).concat(), states(&half, text).concat());
        let d = max_diff(&a, &b);
        let scale = a.iter().map(|x| x.abs()).fold(0.0, f32::max);
        worst = worst.max(d);
        worst_rel = worst_rel.max(d / scale);
        if !text.is_empty() {
            let (ea, eb) = (full.sentence_embedding(text).unwrap(), half.sentence_embedding(text).unwrap());
            worst_cos = worst_cos.min(ea.iter().zip(&eb).map(|(x, y)| x * y).sum());
        }
    }
    println!("f16 vs f32 weights: max |Δ state| = {worst:.2e} ({worst_rel:.2e} of the largest |state|), min cos(sentence) = {worst_cos:.6}");
    assert!(worst < F16_MAX_ABS, "f16 states differ by {worst}");
    assert!(worst_cos > 0.9999, "f16 sentence embedding cosine {worst_cos}");
    // ... and the F16 file also loads on ndarray (cast to F32 on load).
    #[allow(deprecated)]
    let nd = Device::ndarray();
    load_bert(&read(&dir.join(WEIGHTS_F16_FILE)), &BertConfig::minilm_l6(), &nd).unwrap();
}

#[test]
fn checksums_and_corrupt_files_are_clear_errors() {
    let Some(_) = common::text_encoder() else { return };
    let (dir, _) = served_dir();
    let dev = Device::flex();
    let (m, w, t) =
        (read(&dir.join(MANIFEST_FILE)), read(&dir.join(WEIGHTS_F16_FILE)), read(&dir.join(TOKENIZER_FILE)));
    let mut tampered = w.clone();
    tampered[w.len() / 2] ^= 1;
    let e = TextEncoder::from_served_bytes(&m, &tampered, &t, &dev).unwrap_err();
    assert!(matches!(e, TextError::Checksum(_)) && e.to_string().contains("SHA-256"), "{e}");
    let e = TextEncoder::from_served_bytes(&m, &w[..w.len() - 10], &t, &dev).unwrap_err();
    assert!(e.to_string().contains("truncated"), "{e}");
    let e = TextEncoder::from_served_bytes(b"{}", &w, &t, &dev).unwrap_err();
    assert!(matches!(e, TextError::Manifest(_)), "{e}");
    let e = TextEncoder::from_bytes(&w, b"not json", &dev).unwrap_err();
    assert!(matches!(e, TextError::Tokenizer(_)), "{e}");

    // Without a manifest: truncated, garbage and mismatched safetensors.
    let cfg = BertConfig::minilm_l6();
    let msg = |b: &[u8]| load_bert(b, &cfg, &dev).unwrap_err().to_string();
    assert!(msg(&w[..w.len() - 1]).contains("truncated"), "{}", msg(&w[..w.len() - 1]));
    assert!(msg(&w[..100]).contains("truncated"));
    assert!(msg(b"\x05\0\0\0\0\0\0\0hello").contains("JSON"));
    let st = SafeTensors::parse(&w).unwrap();
    let rebuild = |skip: &str, reshape: Option<(&str, Vec<usize>)>| {
        let tensors: Vec<TensorOut> = st
            .tensors
            .iter()
            .filter(|(n, _)| n.as_str() != skip)
            .map(|(n, info)| {
                let mut shape = info.shape.clone();
                if let Some((name, s)) = &reshape {
                    if n == name {
                        shape = s.clone();
                    }
                }
                TensorOut { name: n.clone(), dtype: "F16", shape, data: st.bytes(n).unwrap().into() }
            })
            .collect();
        salad::text::safetensors::write(&tensors, &Default::default())
    };
    let missing = msg(&rebuild("encoder.layer.5.output.dense.bias", None));
    assert!(missing.contains("encoder.layer.5.output.dense.bias") && missing.contains("missing"), "{missing}");
    let reshaped = msg(&rebuild("", Some(("encoder.layer.0.attention.self.query.weight", vec![192, 768]))));
    assert!(reshaped.contains("[192, 768]") && reshaped.contains("expects [384, 384]"), "{reshaped}");
    let fewer_layers = load_bert(&w, &BertConfig::minilm_l6().with_num_layers(4), &dev).unwrap_err().to_string();
    assert!(fewer_layers.contains("unexpected tensor 'encoder.layer.4"), "{fewer_layers}");
}

#[test]
fn converter_writes_f16_without_unused_tensors() {
    let Some(_) = common::text_encoder() else { return };
    let (dir, manifest) = served_dir();
    let w = read(&dir.join(WEIGHTS_F16_FILE));
    let st = SafeTensors::parse(&w).unwrap();
    assert_eq!(st.tensors.len(), weights::expected_tensors(&BertConfig::minilm_l6()).len());
    assert_eq!(st.tensors.len(), 101);
    assert!(st.tensors.values().all(|t| t.dtype == "F16"));
    assert!(!st.tensors.contains_key("pooler.dense.weight") && !st.tensors.contains_key("embeddings.position_ids"));
    let original = read(&weights_dir().join(WEIGHTS_F32_FILE));
    assert_eq!(st.metadata["source_sha256"], weights::sha256_hex(&original));
    let back = Manifest::from_json(&read(&dir.join(MANIFEST_FILE))).unwrap();
    assert_eq!(&back, manifest);
    back.verify(&w, &read(&dir.join(TOKENIZER_FILE))).unwrap();
}

#[test]
fn tokenizer_lower_cases_and_aligns_words() {
    let Some(_) = common::text_encoder() else { return };
    let tok = encoder().tokenizer();
    let t = tok.encode("A Man JUMPS up and down!").unwrap();
    assert_eq!(t.ids, tok.encode("a man jumps up and down!").unwrap().ids, "the normalizer lower-cases");
    assert_eq!(t.tokens, ["[CLS]", "a", "man", "jumps", "up", "and", "down", "!", "[SEP]"]);
    assert_eq!(t.words, ["A", "Man", "JUMPS", "up", "and", "down", "!"], "words keep the prompt's spelling");
    assert_eq!(t.attention_mask, vec![1; 9]);
    let t = tok.encode("someone strolls ahead").unwrap();
    assert_eq!(t.tokens, ["[CLS]", "someone", "stroll", "##s", "ahead", "[SEP]"]);
    assert_eq!(t.word_ids, [None, Some(0), Some(1), Some(1), Some(2), None]);
    assert_eq!(t.tokens_of_word(1), vec![2, 3]);
    assert_eq!(t.words[1], "strolls");
    assert_eq!(tok.unconditional().ids, vec![101, 102]);
    assert_eq!(tok.unconditional().words.len(), 0);
    assert_eq!(tok.vocab_size(), 30522);
}

#[test]
fn tokenizer_rejects_empty_and_too_long_prompts() {
    let Some(_) = common::text_encoder() else { return };
    let tok = encoder().tokenizer();
    for empty in ["", "   ", "\n\t ", "\u{0007}\u{0000}"] {
        assert_eq!(tok.encode(empty).unwrap_err(), TextError::EmptyPrompt, "{empty:?}");
    }
    assert_eq!(encoder().encode("  ").unwrap_err(), TextError::EmptyPrompt);
    // 75 words + [CLS] + [SEP] = 77 fits; one more word does not.
    let words = |n: usize| vec!["walk"; n].join(" ");
    assert_eq!(tok.encode(&words(75)).unwrap().len(), MAX_TOKENS);
    let e = tok.encode(&words(80)).unwrap_err();
    assert_eq!(e, TextError::TooManyTokens { found: 82, max: 77 });
    assert!(e.to_string().contains("82 tokens"), "{e}");
    // Training captions are cut instead, keeping [SEP] last.
    let cut = tok.encode_truncated(&words(80)).unwrap();
    assert_eq!((cut.len(), *cut.ids.last().unwrap(), cut.words.len()), (77, 102, 75));
}

#[test]
fn tokenizer_handles_non_ascii_emoji_and_long_words() {
    let Some(_) = common::text_encoder() else { return };
    let tok = encoder().tokenizer();
    let unk = 100;
    // Accents are stripped, as the uncased model expects.
    let t = tok.encode("Café naïve").unwrap();
    assert_eq!(t.ids, tok.encode("cafe naive").unwrap().ids);
    assert_eq!(t.words, ["Café", "naïve"]);
    // An emoji is its own word, [UNK].
    let t = tok.encode("a person waves 👋 happily").unwrap();
    assert_eq!(t.words, ["a", "person", "waves", "👋", "happily"]);
    assert_eq!(t.ids[t.tokens_of_word(3)[0]], unk);
    // A prompt of only emoji is not empty: a run of emoji is one word, one [UNK].
    let t = tok.encode("🙂🙂").unwrap();
    assert_eq!(
        (t.tokens.as_slice(), t.words.as_slice()),
        (&["[CLS]", "[UNK]", "[SEP]"].map(String::from)[..], &["🙂🙂".to_string()][..])
    );
    // CJK ideographs are split one per word.
    assert_eq!(tok.encode("跳舞").unwrap().words, ["跳", "舞"]);
    // A long word splits into pieces of one word; past 100 characters it is one [UNK].
    let t = tok.encode("pneumonoultramicroscopicsilicovolcanoconiosis").unwrap();
    assert!(t.len() > 5 && t.word_ids[1..t.len() - 1].iter().all(|w| *w == Some(0)), "{:?}", t.tokens);
    let t = tok.encode(&format!("a {} b", "x".repeat(150))).unwrap();
    assert_eq!(t.tokens, ["[CLS]", "a", "[UNK]", "b", "[SEP]"]);
    assert_eq!(t.words[1].len(), 150);
    // Mixed scripts and combining marks do not panic.
    for s in ["Привет мир", "e\u{301}", "مرحبا", "\u{200b}walk\u{feff}", "naïve—dash…"] {
        let t = tok.encode(s).unwrap();
        assert_eq!(t.word_ids.len(), t.ids.len());
        encoder().encode(s).unwrap();
    }
}

#[test]
fn feature_cache_round_trips_and_matches_the_encoder() {
    let Some(_) = common::text_encoder() else { return };
    let enc = encoder();
    let long = vec!["walk"; 90].join(" ");
    let captions = ["a person walks forward.", "a man jumps.", "a person walks forward.", "", long.as_str()];
    let scratch = PathBuf::from(env!("CARGO_TARGET_TMPDIR"));
    for dtype in [CacheDType::F32, CacheDType::F16] {
        let mut calls = 0;
        let cache = FeatureCache::build_with_progress(enc, &captions, dtype, 2, |done, total| {
            calls += 1;
            assert!(done <= total && total == 4);
        })
        .unwrap();
        assert_eq!(calls, 2);
        assert_eq!(cache.len(), 4, "duplicates are stored once");
        let path = scratch.join(format!("captions-{dtype:?}.safetensors"));
        cache.save(&path).unwrap();
        let back = FeatureCache::load(&path).unwrap();
        assert_eq!(back, cache);
        back.check_encoder(enc).unwrap();
        assert_eq!(back.ids(&long).unwrap().len(), MAX_TOKENS);
        let tol = if dtype == CacheDType::F32 { 1e-5 } else { 1e-2 };
        for c in ["a person walks forward.", "a man jumps.", ""] {
            let d = max_diff(&back.features(c).unwrap(), &states(enc, c).concat());
            assert!(d < tol, "{dtype:?} {c:?}: {d}");
        }
        let (x, m) = back.batch(&["a man jumps.", "a person walks forward."], &Device::flex()).unwrap();
        assert_eq!(x.dims(), [2, 7, 384]);
        assert_eq!(m.dims(), [2, 7]);
        println!("{dtype:?} cache of {} captions: {} bytes", back.len(), std::fs::metadata(&path).unwrap().len());
    }
}
