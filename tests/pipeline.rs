//! Generation and editing end to end on small random models with the real
//! text encoder (`scripts/text-encoder/setup.sh` puts it in build/text-encoder).

// Native only: the browser suite is tests/browser/main.rs.
#![cfg(not(target_arch = "wasm32"))]

mod common;
use burn::tensor::Device;
use salad::denoiser::DenoiserConfig;
use salad::diffusion::NoiseSchedule;
use salad::motion::foot_lock::FINISH_SIGMA;
use salad::motion::normalize::Normalizer;
use salad::motion::smooth::smooth_features;
use salad::motion::Features;
use salad::pipeline::bundle::{write_bundle, BUNDLE_FILES};
use salad::pipeline::{Edit, EditRequest, GenerateRequest, Limits, Salad, SaladError};
use salad::text::TextEncoder;
use salad::training::Run;
use salad::vae::{Vae, VaeConfig};
use std::path::PathBuf;
use std::sync::OnceLock;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn small_config() -> DenoiserConfig {
    DenoiserConfig { dim: 32, heads: 4, ff_dim: 64, layers: 3, ..DenoiserConfig::paper() }
}

fn model() -> &'static Salad {
    static M: OnceLock<Salad> = OnceLock::new();
    M.get_or_init(|| {
        let device = Device::flex();
        device.seed(7);
        let text = TextEncoder::from_dir(&root().join("build/text-encoder"), &device)
            .expect("text encoder missing: run scripts/text-encoder/setup.sh");
        let vae = Vae::new(&VaeConfig::web(), &device).unwrap();
        let denoiser = small_config().init(&device).unwrap();
        let normalizer = Normalizer::new(vec![0.0; 263], vec![1.0; 263]).unwrap();
        Salad {
            vae,
            denoiser,
            text,
            normalizer,
            schedule: NoiseSchedule::salad(),
            limits: Limits::default(),
            foot_lock: true,
        }
    })
}

fn req(prompt: &str) -> GenerateRequest {
    GenerateRequest { prompt: prompt.into(), frames: 40, steps: 4, guidance: 7.5, seed: 11 }
}

fn none() -> impl FnMut(usize, usize) -> bool {
    |_, _| true
}

#[test]
fn same_seed_same_motion_and_shapes() {
    let Some(_) = common::text_encoder() else { return };
    let m = model();
    let a = m.generate(&req("a person walks forward"), &mut none()).unwrap();
    let b = m.generate(&req("a person walks forward"), &mut none()).unwrap();
    assert_eq!(a, b);
    assert_eq!(a.frames, 40);
    assert_eq!(a.joints.len(), 40 * 22 * 3);
    assert_eq!(a.features.len(), 40 * 263);
    assert_eq!(a.attention.words, vec!["a", "person", "walks", "forward"]);
    assert_eq!(a.attention.data.len(), 7 * 10 * 4);
    let c = m.generate(&GenerateRequest { seed: 12, ..req("a person walks forward") }, &mut none()).unwrap();
    assert_ne!(a.joints, c.joints, "another seed gives another motion");
}

/// Mean horizontal step of the four foot joints (HumanML3D 7, 10, 8, 11) per frame.
fn foot_steps(m: &salad::pipeline::Motion) -> Vec<f32> {
    let at = |t: usize, j: usize, k: usize| m.joints[(t * 22 + j) * 3 + k];
    (1..m.frames)
        .map(|t| {
            let d = |k| [7, 10, 8, 11].iter().map(|&j| at(t, j, k) - at(t - 1, j, k)).sum::<f32>() / 4.0;
            (d(0).powi(2) + d(2).powi(2)).sqrt()
        })
        .collect()
}

#[test]
fn the_foot_lock_holds_planted_feet_and_keeps_the_poses() {
    let Some(_) = common::text_encoder() else { return };
    let base = model();
    // Contact labels decode near 1 (planted) with these statistics, so the lock engages everywhere.
    let (mut mean, mut std) = (vec![0.0; 263], vec![1.0; 263]);
    mean[259..263].fill(1.0);
    std[259..263].fill(0.01);
    let s = Salad {
        vae: base.vae.clone(),
        denoiser: base.denoiser.clone(),
        text: base.text.clone(),
        normalizer: Normalizer::new(mean, std).unwrap(),
        schedule: NoiseSchedule::salad(),
        limits: Limits::default(),
        foot_lock: false,
    };
    let raw = s.generate(&req("a person walks forward"), &mut none()).unwrap();
    let locked = Salad { foot_lock: true, ..s }.generate(&req("a person walks forward"), &mut none()).unwrap();
    assert!(raw.features.chunks(263).all(|r| r[259..263].iter().all(|&c| c > 0.7)), "the fixture's feet are planted");
    // Random weights slide the feet by frame-to-frame noise; the leg pass
    // pins every planted foot joint where the leg can reach its pin.
    let total = |m| foot_steps(m).iter().sum::<f32>();
    assert!(total(&raw) > 1e-2, "random weights slide the feet");
    assert!(total(&locked) < 0.2 * total(&raw), "planted feet slide less: {} against {}", total(&locked), total(&raw));
    // The root pass changes the root's horizontal velocity and the local
    // velocities, the leg pass the knees', ankles' and toes' positions (and
    // velocities); the last pass smooths the position channels over time. So
    // the heading, the height and the other joints are the raw ones smoothed,
    // and the rotations and the labels stay exactly.
    let smoothed = smooth_features(&Features { dim: 263, data: raw.features.clone() }, 22, FINISH_SIGMA);
    let legs: Vec<usize> = [4, 5, 7, 8, 10, 11].iter().flat_map(|j| 4 + 3 * (j - 1)..4 + 3 * j).collect();
    for (t, ((a, b), m)) in
        raw.features.chunks(263).zip(locked.features.chunks(263)).zip(smoothed.data.chunks(263)).enumerate()
    {
        for k in (67..193).chain(259..263) {
            assert_eq!(a[k], b[k], "feature {k} of frame {t}");
        }
        for k in [0, 3].into_iter().chain((4..67).filter(|k| !legs.contains(k))) {
            assert!((m[k] - b[k]).abs() < 1e-4, "feature {k} of frame {t}: {} against {} smoothed", b[k], m[k]);
        }
    }
}

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

#[test]
fn a_batch_equals_its_single_generations() {
    let Some(_) = common::text_encoder() else { return };
    let m = model();
    let rs = [
        GenerateRequest { frames: 56, seed: 3, ..req("a person waves with the left hand") },
        GenerateRequest { frames: 40, seed: 4, ..req("someone jumps") },
    ];
    let batch = m.generate_batch(&rs, &mut none()).unwrap();
    assert_eq!(batch.len(), 2);
    for (r, b) in rs.iter().zip(&batch) {
        let single = m.generate(r, &mut none()).unwrap();
        assert_eq!(b.frames, single.frames);
        assert_eq!(b.attention.words, single.attention.words);
        assert!(
            max_diff(&b.features, &single.features) < 1e-3,
            "features differ by {}",
            max_diff(&b.features, &single.features)
        );
        assert!(max_diff(&b.attention.data, &single.attention.data) < 1e-4);
    }
    let mixed = [req("a person walks"), GenerateRequest { steps: 5, ..req("a person walks") }];
    assert!(m.generate_batch(&mixed, &mut none()).unwrap_err().to_string().contains("share steps"));
    assert!(m.generate_batch(&[], &mut none()).is_err());
}

#[test]
fn bad_arguments_are_errors() {
    let Some(_) = common::text_encoder() else { return };
    let m = model();
    let bad = |r: GenerateRequest| m.generate(&r, &mut none()).unwrap_err().to_string();
    assert!(bad(GenerateRequest { frames: 42, ..req("walk") }).contains("multiple of 4"));
    assert!(bad(GenerateRequest { frames: 400, ..req("walk") }).contains("between"));
    assert!(bad(GenerateRequest { steps: 0, ..req("walk") }).contains("steps"));
    assert!(bad(GenerateRequest { guidance: f64::NAN, ..req("walk") }).contains("guidance"));
    assert!(bad(req("")).contains("empty"));
    assert!(bad(req(&"walk ".repeat(100))).contains("tokens"));
    let e = EditRequest {
        source: req("a person walks"),
        edit: Edit::Reweight { word: "jumps".into(), scale: 2.0 },
        self_attn_fraction: 0.2,
    };
    assert!(m.edit(&e, &mut none()).unwrap_err().to_string().contains("not in the prompt"));
    let e = EditRequest { edit: Edit::Reweight { word: "walks".into(), scale: 5.0 }, ..e };
    assert!(m.edit(&e, &mut none()).unwrap_err().to_string().contains("between -3 and 3"));
    let e = EditRequest { edit: Edit::WordSwap { target: "a person walks slowly".into(), source_fraction: 0.2 }, ..e };
    assert!(m.edit(&e, &mut none()).unwrap_err().to_string().contains("same number of words"));
    let e = EditRequest { edit: Edit::Mirror { mode: "sideways".into() }, ..e };
    assert!(m.edit(&e, &mut none()).is_err());
    // Still usable after errors.
    assert!(m.generate(&req("a person walks"), &mut none()).is_ok());
}

#[test]
fn cancelling_stops_the_generation() {
    let Some(_) = common::text_encoder() else { return };
    let m = model();
    let mut calls = 0;
    let r = m.generate(&req("a person walks"), &mut |i: usize, _: usize| {
        calls += 1;
        i < 2
    });
    assert_eq!(r.unwrap_err(), SaladError::Cancelled);
    assert_eq!(calls, 2);
}

/// Editing with the edited prompt equal to the source reproduces the source,
/// and the source branch of an edit is plain generation of the source.
#[test]
fn edits_reduce_to_generation() {
    let Some(_) = common::text_encoder() else { return };
    let m = model();
    let plain = m.generate(&req("a person waves the right hand"), &mut none()).unwrap();
    let close = |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0f32, f32::max);
    for edit in [
        Edit::WordSwap { target: "a person waves the right hand".into(), source_fraction: 0.2 },
        Edit::Reweight { word: "right".into(), scale: 1.0 },
        Edit::Refine { target: "a person waves the right hand".into() },
    ] {
        let (src, out) = m
            .edit(
                &EditRequest {
                    source: req("a person waves the right hand"),
                    edit: edit.clone(),
                    self_attn_fraction: 0.2,
                },
                &mut none(),
            )
            .unwrap();
        assert!(close(&src.joints, &out.joints) < 1e-5, "{edit:?}: edit of an identical prompt changed the motion");
        assert!(close(&src.joints, &plain.joints) < 1e-3, "{edit:?}: the source branch differs from plain generation");
    }
    // Word swap that never uses the source maps (τ = T) and injects no
    // self-attention is plain generation of the target prompt.
    let target = "a person waves the left hand";
    let (_, swapped) = m
        .edit(
            &EditRequest {
                source: req("a person waves the right hand"),
                edit: Edit::WordSwap { target: target.into(), source_fraction: 0.0 },
                self_attn_fraction: 0.0,
            },
            &mut none(),
        )
        .unwrap();
    let direct = m.generate(&req(target), &mut none()).unwrap();
    assert!(close(&swapped.joints, &direct.joints) < 1e-3);
    // A real edit changes the motion.
    let (src, mirrored) = m
        .edit(
            &EditRequest {
                source: req("a person waves the right hand"),
                edit: Edit::Mirror { mode: "all".into() },
                self_attn_fraction: 0.2,
            },
            &mut none(),
        )
        .unwrap();
    assert!(close(&src.joints, &mirrored.joints) > 1e-4);
}

#[test]
fn bundles_round_trip_and_refuse_damaged_files() {
    let Some(_) = common::text_encoder() else { return };
    let m = model();
    let dir = std::env::temp_dir().join(format!("salad-bundle-{}", std::process::id()));
    let mut files = std::collections::BTreeMap::new();
    let te = root().join("build/text-encoder/served");
    if !te.join("text-encoder.json").exists() {
        salad::text::weights::convert_weights(&root().join("build/text-encoder"), &te).unwrap();
    }
    for n in ["text-encoder.json", "text-encoder.f16.safetensors", "tokenizer.json"] {
        files.insert(n.to_string(), std::fs::read(te.join(n)).unwrap());
    }
    files.insert("vae.safetensors".into(), m.vae.to_bytes().unwrap());
    files.insert("denoiser.safetensors".into(), m.denoiser.to_bytes(&small_config()).unwrap());
    files.insert("Mean.npy".into(), salad::data::npy::to_bytes(&[263], &[0.0; 263]));
    files.insert("Std.npy".into(), salad::data::npy::to_bytes(&[263], &[1.0; 263]));
    write_bundle(&dir, files, "test", Limits::default()).unwrap();
    // The manifest carries the data's terms; one written before that field existed still reads.
    let manifest = std::fs::read(dir.join("model.json")).unwrap();
    let parsed = salad::pipeline::bundle::BundleManifest::from_json(&manifest).unwrap();
    assert!(parsed.license.contains("CC BY-NC 4.0") && parsed.license.contains("HDM05"), "{}", parsed.license);
    let mut old: serde_json::Value = serde_json::from_slice(&manifest).unwrap();
    old.as_object_mut().unwrap().remove("license");
    let old = salad::pipeline::bundle::BundleManifest::from_json(&serde_json::to_vec(&old).unwrap()).unwrap();
    assert_eq!(old.license, "");
    let device = Device::flex();
    let loaded = Salad::load_dir(&dir, &device).unwrap();
    let a = loaded.generate(&req("a person jumps"), &mut none()).unwrap();
    assert_eq!(a.frames, 40);
    for name in BUNDLE_FILES {
        let p = dir.join(name);
        let good = std::fs::read(&p).unwrap();
        std::fs::write(&p, &good[..good.len() - 1]).unwrap();
        let e = Salad::load_dir(&dir, &device).err().expect("a truncated file must be refused").to_string();
        assert!(e.contains(name), "{name}: {e}");
        std::fs::write(&p, &good).unwrap();
    }
    std::fs::remove_file(dir.join("vae.safetensors")).unwrap();
    assert!(Salad::load_dir(&dir, &device).err().unwrap().to_string().contains("vae.safetensors"));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Three tiny latent clips with cached captions, for the training loop's tests.
fn tiny_latents() -> (salad::text::cache::FeatureCache, Vec<salad::denoiser::data::LatentClip>) {
    use salad::denoiser::data::LatentClip;
    use salad::text::cache::{CacheDType, FeatureCache};
    let captions = ["", "a person walks forward", "a person jumps"];
    let cache = FeatureCache::build(&model().text, &captions, CacheDType::F32, 4).unwrap();
    let clip = |frames: usize, k: usize| LatentClip {
        frames,
        // Smooth in time, distinct per body part, channel and clip.
        mu: (0..frames * 7 * 32)
            .map(|i| (0.3 * (i / 224) as f32 + 0.9 * (i / 32 % 7) as f32 + 0.2 * (i % 32) as f32 + k as f32).sin())
            .collect(),
        logvar: vec![-8.0; frames * 7 * 32],
        captions: vec![captions[1 + k % 2].to_string()],
        weight: 1.0,
    };
    (cache, vec![clip(10, 0), clip(12, 1), clip(8, 2)])
}

fn log_rows(d: &std::path::Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(d.join("log.jsonl")).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect()
}

fn train_losses(d: &std::path::Path) -> Vec<f64> {
    log_rows(d).iter().filter(|r| r["kind"] == "train").map(|r| r["loss"].as_f64().unwrap()).collect()
}

/// The tiny denoiser without dropout, batches of 3 from one length bucket, lr 2e-3.
fn tiny_train_config() -> salad::denoiser::train::DenoiserTrainConfig {
    salad::denoiser::train::DenoiserTrainConfig {
        denoiser: DenoiserConfig { dropout: 0.0, ..small_config() },
        batch_size: 3,
        lr: 2e-3,
        warmup_steps: 1,
        length_buckets: 1,
        ..Default::default()
    }
}

/// The hand-written backward and burn's autodiff train alike: 50 fixed-seed
/// steps give the same loss curve (no dropout, so the runs see the same numbers).
#[test]
fn hand_written_and_autodiff_training_give_the_same_loss_curve() {
    use salad::denoiser::train::{train, DenoiserTrainConfig};
    let (cache, clips) = tiny_latents();
    let cfg = DenoiserTrainConfig {
        max_steps: 50,
        val_every: 0,
        log_every: 5,
        checkpoint_minutes: 1e9,
        cond_drop: 0.0,
        ..tiny_train_config()
    };
    let dev = Device::flex().autodiff();
    // Both start from one weights file: the device's random stream is shared with tests running beside.
    let init = std::env::temp_dir().join(format!("salad-backprop-init-{}.bin", std::process::id()));
    std::fs::write(&init, cfg.denoiser.init(&Device::flex()).unwrap().to_bytes(&cfg.denoiser).unwrap()).unwrap();
    let mut curves = vec![];
    for hand_backward in [true, false] {
        let dir = std::env::temp_dir().join(format!("salad-backprop-{hand_backward}-{}", std::process::id()));
        std::fs::remove_dir_all(&dir).ok();
        let run = DenoiserTrainConfig { hand_backward, init: Some(init.clone()), ..cfg.clone() };
        train(&dev, &run, &clips, &[], &cache, Run::new(&dir)).unwrap();
        curves.push(train_losses(&dir));
        std::fs::remove_dir_all(&dir).ok();
    }
    std::fs::remove_file(&init).ok();
    assert_eq!(curves[0].len(), 10);
    for (a, b) in curves[0].iter().zip(&curves[1]) {
        assert!((a - b).abs() <= 1e-3 * b.abs(), "hand-written {:?} vs autodiff {:?}", curves[0], curves[1]);
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    assert!(mean(&curves[0][7..]) < 0.95 * mean(&curves[0][..3]), "the loss falls: {:?}", curves[0]);
}

/// The denoiser's training loop on three tiny latent clips: the loss falls,
/// checkpoints resume, and fine-tuning starts from the given weights.
#[test]
fn denoiser_training_learns_resumes_and_fine_tunes() {
    use salad::denoiser::train::{train, DenoiserTrainConfig, TrainError};
    let (cache, clips) = tiny_latents();
    let cfg = DenoiserTrainConfig {
        max_steps: 200,
        val_every: 50,
        log_every: 50,
        checkpoint_minutes: 0.0,
        ..tiny_train_config()
    };
    let dir = std::env::temp_dir().join(format!("salad-denoiser-train-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    let dev = Device::flex().autodiff();
    train(&dev, &cfg, &clips, &clips, &cache, Run::new(&dir)).unwrap();
    let rows = log_rows;
    let log = rows(&dir);
    let train_loss: Vec<f64> =
        log.iter().filter(|r| r["kind"] == "train").map(|r| r["loss"].as_f64().unwrap()).collect();
    let val_loss: Vec<f64> = log.iter().filter(|r| r["kind"] == "val").map(|r| r["loss"].as_f64().unwrap()).collect();
    assert_eq!((train_loss.len(), val_loss.len()), (4, 4));
    assert!(val_loss[3] < 0.8 * val_loss[0], "validation loss {val_loss:?}");
    for f in ["checkpoint/model.bpk", "checkpoint/optim.bpk", "checkpoint/state.json", "denoiser.safetensors"] {
        assert!(dir.join(f).exists(), "{f}");
    }
    // Resume to 210 steps: the log goes on from step 200.
    train(
        &dev,
        &DenoiserTrainConfig { max_steps: 210, ..cfg.clone() },
        &clips,
        &clips,
        &cache,
        Run::new(&dir).resume(true),
    )
    .unwrap();
    let steps: Vec<u64> = rows(&dir).iter().filter_map(|r| r["step"].as_u64()).collect();
    assert_eq!(*steps.last().unwrap(), 210);
    // A different architecture refuses to resume.
    let other = DenoiserTrainConfig { denoiser: DenoiserConfig { ff_dim: 32, ..cfg.denoiser.clone() }, ..cfg.clone() };
    let err = train(&dev, &other, &clips, &clips, &cache, Run::new(&dir).resume(true)).unwrap_err();
    assert!(matches!(&err, TrainError::Config(m) if m.contains("differs")), "{err}");
    // Fine-tuning at lr 0 writes back the very weights it started from.
    let init = dir.join("denoiser.safetensors");
    let ft = DenoiserTrainConfig { init: Some(init.clone()), lr: 0.0, max_steps: 2, val_every: 0, ..cfg.clone() };
    train(&dev, &ft, &clips, &clips, &cache, Run::new(dir.join("ft"))).unwrap();
    assert_eq!(std::fs::read(dir.join("ft/denoiser.safetensors")).unwrap(), std::fs::read(&init).unwrap());
    let wrong = DenoiserTrainConfig { denoiser: other.denoiser, ..ft.clone() };
    let err = train(&dev, &wrong, &clips, &clips, &cache, Run::new(dir.join("ft2"))).unwrap_err();
    assert!(matches!(&err, TrainError::Config(m) if m.contains("differs")), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

/// Re-weighting scales every token of the word wherever it occurs, as Prompt-to-Prompt's
/// `get_word_inds` does for a word given as text; a word split into pieces gives all of them.
#[test]
fn reweighting_takes_every_occurrence_and_piece_of_the_word() {
    let Some(_) = common::text_encoder() else { return };
    let tok = model().text.tokenizer();
    let t = tok.encode("a person raises the right hand, then the right foot").unwrap();
    let right = salad::pipeline::word_tokens(&t, "RIGHT").unwrap();
    assert_eq!(right.len(), 2, "{right:?}");
    assert!(right.iter().all(|&i| t.word_ids[i].is_some_and(|w| t.words[w as usize] == "right")));
    let t = tok.encode("a person pirouettes").unwrap();
    let pieces = salad::pipeline::word_tokens(&t, "pirouettes").unwrap();
    assert!(pieces.len() > 1 && pieces.windows(2).all(|w| w[1] == w[0] + 1), "{pieces:?}");
    assert!(salad::pipeline::word_tokens(&t, "jumps").is_err());
}

/// The word swap's source share defaults to the official code's 0.2 on every surface.
#[test]
fn every_surface_defaults_to_the_papers_source_share() {
    use salad::pipeline::DEFAULT_SOURCE_FRACTION;
    assert_eq!(DEFAULT_SOURCE_FRACTION, 0.2);
    let e: Edit = serde_json::from_str(r#"{"kind":"word_swap","target":"a person runs"}"#).unwrap();
    assert_eq!(e, Edit::WordSwap { target: "a person runs".into(), source_fraction: DEFAULT_SOURCE_FRACTION });
    let page = std::fs::read_to_string(root().join("web/index.html")).unwrap();
    let input = page.split("id=\"swapTau\"").nth(1).and_then(|r| r.split('>').next()).expect("the page's swap input");
    assert!(input.contains(&format!("value=\"{DEFAULT_SOURCE_FRACTION}\"")), "page: {input}");
    let npm = std::fs::read_to_string(root().join("web/npm/README.md")).unwrap();
    for (i, _) in npm.match_indices("source_fraction:") {
        assert!(
            npm[i..].starts_with(&format!("source_fraction: {DEFAULT_SOURCE_FRACTION}")),
            "npm README: {}",
            &npm[i..i + 30]
        );
    }
}

/// Inpainting keeps the chosen tokens of the source latent exactly, regenerates
/// the others, reads a user's BVH as its source, and refuses bad keep sets
/// with the generator still usable after.
#[test]
fn inpainting_keeps_the_chosen_tokens_and_refuses_bad_keep_sets() {
    let Some(_) = common::text_encoder() else { return };
    use salad::pipeline::{InpaintRequest, Keep};
    let m = model();
    let r = GenerateRequest { frames: 48, ..req("a person walks forward") };
    let source = m.run(m.start_generate(&r).unwrap(), &mut none()).unwrap().remove(0);
    let z0 = source.z.clone();
    let inpaint = |keep: Keep, z: burn::tensor::Tensor<4>| {
        let r = InpaintRequest { generate: GenerateRequest { prompt: "a person sits down".into(), ..r.clone() }, keep };
        m.run(m.start_inpaint(z, &r)?, &mut none()).map(|mut l| l.remove(0).z)
    };
    // Frames 0-16 are tokens 0-3; legs are parts 1 and 2.
    let out =
        inpaint(Keep { frames: vec![[0, 16]], parts: vec!["legs".into()], ..Keep::default() }, z0.clone()).unwrap();
    let diff = |a: burn::tensor::Tensor<4>, b: burn::tensor::Tensor<4>| -> f32 { (a - b).abs().max().into_scalar() };
    assert!(diff(out.clone().narrow(1, 0, 4), z0.clone().narrow(1, 0, 4)) < 1e-6, "kept frames");
    assert!(diff(out.clone().narrow(2, 1, 2), z0.clone().narrow(2, 1, 2)) < 1e-6, "kept legs");
    let free = out.clone().narrow(1, 4, 8).narrow(2, 3, 4);
    assert!(diff(free, z0.clone().narrow(1, 4, 8).narrow(2, 3, 4)) > 1e-3, "the rest is regenerated");
    // RePaint's resampling: every step but the last runs twice, counted in the progress;
    // the kept tokens hold, the rest differs from one pass, the same seed repeats it.
    let twice = Keep { frames: vec![[0, 16]], resample: 1, ..Keep::default() };
    let rr =
        InpaintRequest { generate: GenerateRequest { prompt: "a person sits down".into(), ..r.clone() }, keep: twice };
    let mut seen = Vec::new();
    let resampled = m
        .run(m.start_inpaint(z0.clone(), &rr).unwrap(), &mut |d: usize, t: usize| {
            seen.push((d, t));
            true
        })
        .unwrap()
        .remove(0)
        .z;
    assert_eq!(seen.len(), 2 * r.steps - 1, "{seen:?}");
    assert_eq!(*seen.last().unwrap(), (2 * r.steps - 1, 2 * r.steps - 1));
    assert!(diff(resampled.clone().narrow(1, 0, 4), z0.clone().narrow(1, 0, 4)) < 1e-6, "kept frames, resampled");
    let once = inpaint(Keep { frames: vec![[0, 16]], ..Keep::default() }, z0.clone()).unwrap();
    assert!(diff(resampled.clone(), once) > 1e-3, "resampling changes what is regenerated");
    let again = m.run(m.start_inpaint(z0.clone(), &rr).unwrap(), &mut none()).unwrap().remove(0).z;
    assert_eq!(diff(again, resampled), 0.0, "same seed, same resampled motion");
    // A user's motion file as the source: a BVH written by the exporter, read back.
    let motion = m.finish(source).unwrap();
    let dir = std::env::temp_dir().join(format!("salad-inpaint-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bvh = dir.join("walk.bvh");
    std::fs::write(&bvh, salad::bvh::write_bvh(&salad::HUMANML3D, &motion.poses(), 20.0).unwrap()).unwrap();
    let f = salad::data::convert::motion_file_features(&bvh).unwrap();
    assert!(f.frames() >= 44, "{} frames read back", f.frames());
    let z = m.encode(&salad::motion::Features { dim: 263, data: f.data[..44 * 263].to_vec() }).unwrap();
    let r44 = InpaintRequest {
        generate: GenerateRequest { frames: 44, ..r.clone() },
        keep: Keep { frames: vec![[0, 20]], ..Keep::default() },
    };
    assert!(m.inpaint(z, &r44, &mut none()).is_ok());
    std::fs::write(dir.join("bad.bvh"), "HIERARCHY\nROOT Hips\n{\n").unwrap();
    let e = salad::data::convert::motion_file_features(&dir.join("bad.bvh")).unwrap_err();
    assert!(matches!(e, salad::data::DataError::Bvh(_)), "{e:?}");
    let e = e.to_string();
    assert!(e.contains("bad.bvh") && e.contains("line 3"), "{e}");
    let e = salad::data::convert::motion_file_features(&dir.join("walk.txt")).unwrap_err().to_string();
    assert!(e.contains(".bvh (or .bvh.gz) or a .npy"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
    // Bad keep sets and a source of the wrong length are errors.
    let err = |keep: Keep, z| inpaint(keep, z).unwrap_err().to_string();
    assert!(err(Keep::default(), z0.clone()).contains("nothing is kept"));
    assert!(err(Keep { frames: vec![[0, 400]], ..Keep::default() }, z0.clone()).contains("0-400"));
    assert!(err(Keep { parts: vec!["tail".into()], ..Keep::default() }, z0.clone()).contains("tail"));
    assert!(err(Keep { frames: vec![[0, 8]], resample: 5, ..Keep::default() }, z0.clone()).contains("resample"));
    assert!(err(Keep { frames: vec![[0, 8]], ..Keep::default() }, z0.clone().narrow(1, 0, 6)).contains("source latent"));
    assert!(m.generate(&req("a person walks"), &mut none()).is_ok());
}

/// A source longer than one window is inpainted window after window: kept frames
/// and parts in every window come out as the source, a window with nothing to
/// regenerate is the source as it is, progress counts every window's steps, the
/// same seed gives the same motion, and a source past the longest is an error.
#[test]
fn long_sources_are_inpainted_in_windows() {
    let Some(_) = common::text_encoder() else { return };
    use salad::pipeline::{window_spans, InpaintRequest, Keep};
    let m = model();
    // 12 s of source: 60 latent tokens, windows [0, 49) and [39, 60).
    assert_eq!(window_spans(60, 10, 49), vec![[0, 49], [39, 60]]);
    let z = burn::tensor::Tensor::<4>::random(
        [1, 60, 7, m.vae.config.latent_dim],
        burn::tensor::Distribution::Normal(0.0, 1.0),
        &m.device(),
    );
    let generate = GenerateRequest { frames: 240, steps: 3, ..req("a person sits down") };
    let run = |keep: Keep, progress: &mut dyn salad::pipeline::Progress| {
        let r = InpaintRequest { generate: generate.clone(), keep };
        m.run(m.start_inpaint(z.clone(), &r)?, progress).map(|mut l| l.remove(0))
    };
    let diff = |a: burn::tensor::Tensor<4>, b: burn::tensor::Tensor<4>| -> f32 { (a - b).abs().max().into_scalar() };
    let tokens = |t: &burn::tensor::Tensor<4>, a: usize, n: usize| t.clone().narrow(1, a, n);
    // The first and last 2 s kept: tokens 0-9 and 50-59, the latter in the second window.
    let ends = Keep { frames: vec![[0, 40], [200, 240]], ..Keep::default() };
    let mut seen = Vec::new();
    let out = run(ends.clone(), &mut |d: usize, t: usize| {
        seen.push((d, t));
        true
    })
    .unwrap();
    assert_eq!(out.z.dims(), [1, 60, 7, m.vae.config.latent_dim]);
    assert_eq!(seen.len(), 6, "two windows of 3 steps: {seen:?}");
    assert_eq!(*seen.last().unwrap(), (6, 6));
    assert!(diff(tokens(&out.z, 0, 10), tokens(&z, 0, 10)) < 1e-6, "kept start");
    assert!(diff(tokens(&out.z, 50, 10), tokens(&z, 50, 10)) < 1e-6, "kept end, in the second window");
    assert!(diff(tokens(&out.z, 10, 40), tokens(&z, 10, 40)) > 1e-2, "the middle is regenerated");
    assert_eq!(out.heat.dims()[0], 60 * 7, "the heat map covers every token");
    let again = run(ends, &mut none()).unwrap();
    assert_eq!(diff(again.z, out.z.clone()), 0.0, "same seed, same motion");
    // Kept legs hold in both windows.
    let legs = run(Keep { parts: vec!["legs".into()], ..Keep::default() }, &mut none()).unwrap();
    assert!(diff(legs.z.clone().narrow(2, 1, 2), z.clone().narrow(2, 1, 2)) < 1e-6, "kept legs over 12 s");
    assert!(diff(legs.z.narrow(1, 49, 11).narrow(2, 4, 2), z.clone().narrow(1, 49, 11).narrow(2, 4, 2)) > 1e-2);
    // The first window all kept: it is the source as it is; only the second runs.
    let mut seen = Vec::new();
    let most = run(Keep { frames: vec![[0, 200]], ..Keep::default() }, &mut |d: usize, t: usize| {
        seen.push((d, t));
        true
    })
    .unwrap();
    assert_eq!(seen, [(4, 6), (5, 6), (6, 6)], "the copied window's steps count done with the other's first");
    assert!(diff(tokens(&most.z, 0, 50), tokens(&z, 0, 50)) < 1e-6);
    assert!(diff(tokens(&most.z, 50, 10), tokens(&z, 50, 10)) > 1e-2);
    // The whole pipeline: the decoded motion has the source's length.
    let motion = m
        .inpaint(
            z.clone(),
            &InpaintRequest { generate: generate.clone(), keep: Keep { frames: vec![[0, 40]], ..Keep::default() } },
            &mut none(),
        )
        .unwrap();
    assert_eq!(motion.frames, 240);
    assert_eq!(motion.attention.frames, 60);
    // Past the longest (120 s) is an error naming it; the generator is usable after.
    let n = m.limits.max_long_frames / 4 + 1;
    let huge = burn::tensor::Tensor::<4>::zeros([1, n, 7, m.vae.config.latent_dim], &m.device());
    let r = InpaintRequest {
        generate: GenerateRequest { frames: 4 * n, ..generate.clone() },
        keep: Keep { frames: vec![[0, 40]], ..Keep::default() },
    };
    let e = m.start_inpaint(huge, &r).err().expect("too long").to_string();
    assert!(e.contains("120.0 s"), "{e}");
    // Too short for any window, and a prompt too long even where the first window is
    // copied whole: errors at the start, not a window that fails later.
    let r = InpaintRequest {
        generate: GenerateRequest { frames: 36, ..generate.clone() },
        keep: Keep { frames: vec![[0, 8]], ..Keep::default() },
    };
    let e = m.start_inpaint(z.clone().narrow(1, 0, 9), &r).err().expect("too short").to_string();
    assert!(e.contains("40 to 2400 frames"), "{e}");
    let words = vec!["walks"; 100].join(" ");
    let r = InpaintRequest {
        generate: GenerateRequest { prompt: format!("a person {words}"), ..generate.clone() },
        keep: Keep { frames: vec![[0, 200]], ..Keep::default() },
    };
    let e = m.start_inpaint(z.clone(), &r).err().expect("a prompt too long").to_string();
    assert!(e.contains("token"), "{e}");
    let r = InpaintRequest {
        generate: GenerateRequest { frames: 242, ..generate.clone() },
        keep: Keep { frames: vec![[0, 40]], ..Keep::default() },
    };
    assert!(m.start_inpaint(z.clone(), &r).err().expect("not a multiple of 4").to_string().contains("multiple of 4"));
    assert!(m.generate(&req("a person walks"), &mut none()).is_ok());
}

/// A timeline longer than one window comes out whole and the same twice,
/// with progress over every window; bad timelines are errors.
#[test]
fn timelines_make_long_motions() {
    let Some(_) = common::text_encoder() else { return };
    use salad::pipeline::{Segment, TimelineRequest};
    let m = model();
    let seg = |p: &str, start: f64, end: f64| Segment { prompt: p.into(), start, end };
    let r = TimelineRequest {
        segments: vec![
            seg("a person walks forward", 0.0, 6.0),
            seg("a person turns left", 6.0, 9.0),
            seg("a person sits down", 9.0, 14.0),
        ],
        steps: 3,
        guidance: 5.5,
        seed: 4,
    };
    let mut seen = Vec::new();
    let a = m.generate_timeline(&r, &mut |done: usize, total: usize| {
        seen.push((done, total));
        true
    });
    let a = a.unwrap();
    assert_eq!(a.frames, 280, "14 s at 20 fps");
    assert_eq!(a.joints.len(), 280 * 66);
    assert!(a.joints.iter().all(|v| v.is_finite()));
    assert_eq!(seen.len(), 9, "3 windows of 3 steps");
    assert_eq!(*seen.last().unwrap(), (9, 9));
    let b = m.generate_timeline(&r, &mut none()).unwrap();
    assert_eq!(a.joints, b.joints, "same seed, same motion");
    // The first window (6 s: 30 tokens) comes out as generated alone up to the seam;
    // its last SEAM_TOKENS are the second window's, eased into its prompt.
    use salad::pipeline::timeline::SEAM_TOKENS;
    let joined = m.run(m.start_timeline(&r).unwrap(), &mut none()).unwrap().remove(0).z;
    let first =
        GenerateRequest { prompt: "a person walks forward".into(), frames: 120, steps: 3, guidance: 5.5, seed: 4 };
    let alone = m.run(m.start_generate(&first).unwrap(), &mut none()).unwrap().remove(0).z;
    let diff = |a: burn::tensor::Tensor<4>, b: burn::tensor::Tensor<4>| -> f32 { (a - b).abs().max().into_scalar() };
    let kept = 30 - SEAM_TOKENS;
    assert!(diff(joined.clone().narrow(1, 0, kept), alone.clone().narrow(1, 0, kept)) < 1e-6, "before the seam");
    assert!(diff(joined.narrow(1, kept, SEAM_TOKENS), alone.narrow(1, kept, SEAM_TOKENS)) > 1e-4, "the seam is eased");
    let mut calls = 0;
    let cancelled = m.generate_timeline(&r, &mut |_: usize, _: usize| {
        calls += 1;
        calls < 5
    });
    assert_eq!(cancelled.unwrap_err(), SaladError::Cancelled);
    let bad = |segments: Vec<Segment>| {
        m.generate_timeline(&TimelineRequest { segments, ..r.clone() }, &mut none()).unwrap_err().to_string()
    };
    assert!(bad(vec![seg("a person walks", 0.0, 600.0)]).contains("at most 120"), "a 10-minute request");
    assert!(bad(vec![seg("", 0.0, 6.0)]).contains("empty"));
    assert!(bad(vec![]).contains("at least one segment"));
    assert!(m.generate(&req("a person walks"), &mut none()).is_ok());
}

/// The geometric mirror reflects the joints, swaps the parts' attention, and
/// is its own inverse; a motion without features is an error.
/// DDIM inversion of a latent the model made (guidance 1, 20 steps) finds the noise it
/// came from, and an edit from that noise regenerates the latent, far closer than an edit
/// from other noise; a noise of the wrong shape is an error.
#[test]
fn inversion_finds_the_noise_and_regenerates_the_latent() {
    let Some(_) = common::text_encoder() else { return };
    let m = model();
    let prompt = "a person walks forward";
    let r = GenerateRequest { prompt: prompt.into(), frames: 40, steps: 20, guidance: 1.0, seed: 3 };
    let z0 = m.run(m.start_generate(&r).unwrap(), &mut none()).unwrap().remove(0).z;
    let noise = m.invert(z0.clone(), prompt, 20, &mut none()).unwrap();
    let rms =
        |a: &[f32], b: &[f32]| (a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f32>() / a.len() as f32).sqrt();
    let seed_noise = salad::pipeline::initial_noise(3, 10, m.vae.config.latent_dim, &m.device());
    let (found, want) = (values(noise.clone()), values(seed_noise));
    let off = rms(&found, &want);
    println!("inverted noise: rms {off:.4} from the seed's noise");
    let edit = EditRequest {
        source: r.clone(),
        edit: Edit::WordSwap { target: prompt.into(), source_fraction: 0.2 },
        self_attn_fraction: 0.2,
    };
    let regen = |noise| values(m.run(m.start_edit_from(&edit, noise).unwrap(), &mut none()).unwrap().remove(0).z);
    let z = values(z0);
    let (back, other) =
        (rms(&regen(noise), &z), rms(&regen(salad::pipeline::initial_noise(99, 10, 32, &m.device())), &z));
    println!("regenerated: rms {back:.4} from the latent (from other noise {other:.4})");
    // Two independent noises lie sqrt(2) apart (rms); measured here: 0.13, and 0.12 against 1.29.
    assert!(off < 0.2 * std::f32::consts::SQRT_2, "the inverted noise is {off} from the seed's");
    assert!(back < 0.2 * other, "inversion regenerates at {back}, other noise at {other}");
    let wrong = salad::pipeline::initial_noise(3, 12, 32, &m.device());
    let e = m.start_edit_from(&edit, wrong).map(|_| ()).unwrap_err().to_string();
    assert!(e.contains("noise"), "{e}");
    let e =
        m.start_invert(burn::tensor::Tensor::zeros([1, 10, 7, 5], &m.device()), prompt, 20).map(|_| ()).unwrap_err();
    assert!(e.to_string().contains("latent"), "{e}");
}

#[test]
fn reflecting_mirrors_the_joints_exactly() {
    let Some(_) = common::text_encoder() else { return };
    let m = model();
    let a = m.generate(&req("a person waves the right hand"), &mut none()).unwrap();
    let r = m.reflect(&a).unwrap();
    let mirror = salad::HUMANML3D.mirror;
    let (pa, pr) = (a.poses(), r.poses());
    for (fa, fr) in pa.iter().zip(&pr) {
        for (j, p) in fr.iter().enumerate() {
            let q = fa[mirror[j]];
            assert!((p[0] + q[0]).abs() < 1e-4 && (p[1] - q[1]).abs() < 1e-4 && (p[2] - q[2]).abs() < 1e-4);
        }
    }
    let per_part = a.attention.frames * a.attention.words.len();
    assert_eq!(r.attention.data[4 * per_part..5 * per_part], a.attention.data[5 * per_part..6 * per_part]);
    assert_eq!(m.reflect(&r).unwrap().features, a.features);
    let empty = salad::pipeline::Motion { features: vec![], ..a.clone() };
    assert!(m.reflect(&empty).is_err());
}

fn values<const D: usize>(t: burn::tensor::Tensor<D>) -> Vec<f32> {
    t.into_data().convert::<f32>().try_into_vec::<f32>().unwrap()
}

/// The browser's two-worker guidance: the unconditional branch computed apart
/// (`unconditional_velocity`) and handed to `step_with_unconditional` gives the
/// batched job's latents and attention, rows of different lengths included, and
/// the same for inpainting and timelines of several windows.
#[test]
fn the_unconditional_branch_apart_gives_the_batched_steps() {
    let Some(_) = common::text_encoder() else { return };
    use salad::pipeline::{Job, SplitStep};
    let m = model();
    let rs = [req("a person walks forward"), GenerateRequest { frames: 48, seed: 3, ..req("a person jumps") }];
    let mut batched = m.start_generate_batch(&rs).unwrap();
    let mut apart = m.start_generate_batch(&rs).unwrap();
    let cond = m.unconditional(&apart.pending(m).unwrap().2).unwrap();
    while batched.done() < batched.total() {
        batched.step(m);
        let (z, t, _) = apart.pending(m).unwrap();
        let vu = m.unconditional_velocity(z, t, &cond).unwrap();
        apart.step_with_unconditional(m, vu).unwrap();
    }
    assert!(apart.pending(m).is_none() && apart.done() == 4);
    for (a, b) in batched.latents().into_iter().zip(apart.latents()) {
        assert!(max_diff(&values(a.z), &values(b.z)) < 1e-5, "latents");
        assert!(max_diff(&values(a.heat), &values(b.heat)) < 1e-5, "attention");
    }
    // Inpainting (a long source in two windows, one of them copied whole) and a
    // timeline split the same way: each equals its one-worker job.
    use salad::pipeline::{InpaintRequest, Keep, Segment, TimelineRequest};
    fn split_run<J: SplitStep>(m: &Salad, mut job: J) -> Vec<salad::pipeline::Latents> {
        while let Some((z, t, frames)) = job.pending(m) {
            let vu = m.unconditional_velocity(z, t, &m.unconditional(&frames).unwrap()).unwrap();
            job.step_with_unconditional(m, vu).unwrap();
        }
        assert_eq!(job.done(), job.total());
        job.latents()
    }
    let same = |a: Vec<salad::pipeline::Latents>, b: Vec<salad::pipeline::Latents>, what: &str| {
        assert_eq!(a.len(), 1, "{what}");
        assert!(max_diff(&values(a[0].z.clone()), &values(b[0].z.clone())) < 1e-5, "{what}: latents");
        assert!(max_diff(&values(a[0].heat.clone()), &values(b[0].heat.clone())) < 1e-5, "{what}: attention");
    };
    let z = burn::tensor::Tensor::<4>::random(
        [1, 60, 7, m.vae.config.latent_dim],
        burn::tensor::Distribution::Normal(0.0, 1.0),
        &m.device(),
    );
    let generate = GenerateRequest { frames: 240, steps: 3, ..req("a person sits down") };
    for (frames, resample) in [(vec![[0, 40], [200, 240]], 0), (vec![[0, 200]], 0), (vec![[0, 40]], 1)] {
        let r = InpaintRequest { generate: generate.clone(), keep: Keep { frames, resample, ..Keep::default() } };
        let stepped = m.run(m.start_inpaint(z.clone(), &r).unwrap(), &mut none()).unwrap();
        same(split_run(m, m.start_inpaint(z.clone(), &r).unwrap()), stepped, "inpainting");
    }
    let segment = |prompt: &str, start: f64, end: f64| Segment { prompt: prompt.into(), start, end };
    let r = TimelineRequest {
        segments: vec![segment("a person walks", 0.0, 6.0), segment("a person waves", 6.0, 12.0)],
        steps: 3,
        guidance: 5.0,
        seed: 4,
    };
    let stepped = m.run(m.start_timeline(&r).unwrap(), &mut none()).unwrap();
    same(split_run(m, m.start_timeline(&r).unwrap()), stepped, "timeline");

    // Shapes that do not fit are errors, not panics.
    let mut one = m.start_generate(&req("a person walks")).unwrap();
    let (z, t, _) = one.pending(m).unwrap();
    let wrong = burn::tensor::Tensor::<4>::zeros([1, 3, 7, 4], &z.device());
    assert!(matches!(one.step_with_unconditional(m, wrong.clone()), Err(SaladError::Argument(_))));
    assert!(matches!(m.unconditional_velocity(wrong, t, &cond), Err(SaladError::Argument(_))));
    assert!(matches!(m.unconditional_velocity(z, t, &cond), Err(SaladError::Argument(_))), "one row against two");
}
