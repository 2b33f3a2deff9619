//! Native reference numbers for the browser parity test (tests/browser/main.rs):
//! a fixed-seed generation and edit on the bundle in build/model-random, run
//! with `Salad::generate` / `Salad::edit` on burn's ndarray backend, written to
//! target/browser-fixture/reference.json, with the text encoder's hidden states
//! for the sentences of tests/fixtures/text/minilm_reference.json. The bundle's weights are random and
//! made per machine, so the fixture is made per run (tests/run.sh runs this
//! before the browser tests) and records the bundle's checksums.

#![cfg(not(target_arch = "wasm32"))]

use salad::pipeline::{Edit, EditRequest, GenerateRequest, InpaintRequest, Keep, Salad, Segment, TimelineRequest};
use std::path::Path;

#[test]
fn write_browser_reference() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let dir = root.join("build/model-random");
    assert!(
        dir.join("model.json").exists(),
        "no bundle at {}: make one with `cargo run -p salad -- init-model` (tests/run.sh does)",
        dir.display()
    );
    #[allow(deprecated)]
    let dev = burn::tensor::Device::ndarray();
    let mut s = Salad::load_dir(&dir, &dev).expect("bundle loads");
    let req = GenerateRequest {
        prompt: "a person walks forward and waves".into(),
        frames: 40,
        steps: 4,
        guidance: 7.5,
        seed: 7,
    };
    let m = s.generate(&req, &mut |_: usize, _: usize| true).expect("generate");
    let er = EditRequest { source: req.clone(), edit: Edit::Mirror { mode: "upper".into() }, self_attn_fraction: 0.2 };
    let (src, ed) = s.edit(&er, &mut |_: usize, _: usize| true).expect("edit");
    s.foot_lock = false;
    let raw = s.generate(&req, &mut |_: usize, _: usize| true).expect("generate without the foot lock");
    s.foot_lock = true;
    // Inpainting the generated motion as a user's source (its features encoded), a
    // two-window timeline, and the exact mirror.
    let z = s.encode(&salad::motion::Features { dim: 263, data: m.features.clone() }).expect("encode");
    let ir = InpaintRequest {
        generate: GenerateRequest { prompt: "a person sits down".into(), ..req.clone() },
        keep: Keep { frames: vec![[0, 12]], parts: vec!["legs".into()], ..Keep::default() },
    };
    let inpainted = s.inpaint(z, &ir, &mut |_: usize, _: usize| true).expect("inpaint");
    let tr = TimelineRequest {
        segments: vec![
            Segment { prompt: "a person walks forward".into(), start: 0.0, end: 9.0 },
            Segment { prompt: "a person sits down".into(), start: 9.0, end: 12.0 },
        ],
        steps: 3,
        guidance: 5.5,
        seed: 2,
    };
    let long = s.generate_timeline(&tr, &mut |_: usize, _: usize| true).expect("timeline");
    let reflected = s.reflect(&m).expect("reflect");
    // The served (f16) text encoder's full hidden states for the numpy fixture's sentences.
    let fx: serde_json::Value =
        serde_json::from_slice(&std::fs::read(root.join("tests/fixtures/text/minilm_reference.json")).unwrap())
            .unwrap();
    let text: Vec<serde_json::Value> = fx["sentences"]
        .as_array()
        .unwrap()
        .iter()
        // The fixture's empty-prompt case is a tokenizer error, tested natively.
        .filter_map(|c| {
            let prompt = c["text"].as_str().unwrap();
            let f = s.text.encode(prompt).ok()?;
            let hidden: Vec<f32> = f.hidden.into_data().convert::<f32>().try_into_vec::<f32>().unwrap();
            Some(serde_json::json!({ "text": prompt, "ids": f.tokens[0].ids, "hidden": hidden }))
        })
        .collect();
    assert!(text.len() >= 3, "the text fixture has sentences");
    let manifest: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("model.json")).unwrap()).unwrap();
    let out = serde_json::json!({
        "model": manifest["files"],
        "request": req,
        "edit": er,
        "generate": m,
        "generate_no_foot_lock": raw,
        "edit_source": src,
        "edit_edited": ed,
        "inpaint_request": { "prompt": ir.generate.prompt, "steps": req.steps, "guidance": req.guidance, "seed": req.seed, "keep": ir.keep },
        "inpaint": inpainted,
        "timeline_request": tr,
        "timeline": long,
        "reflect": reflected,
        "text": text,
    });
    let od = root.join("target/browser-fixture");
    std::fs::create_dir_all(&od).unwrap();
    std::fs::write(od.join("reference.json"), serde_json::to_vec(&out).unwrap()).unwrap();
    write_corrupt_bundle(&dir, &od.join("corrupt-model"));
    assert_eq!(m.frames, 40);
    assert_eq!(long.frames, 240);
    assert_eq!(m.joints.len(), 40 * 66);
}

/// The bundle with one byte of Std.npy flipped and its manifest unchanged: the
/// browser's loader must refuse it by checksum and cache none of it.
fn write_corrupt_bundle(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let mut bytes = std::fs::read(e.path()).unwrap();
        if e.file_name() == "Std.npy" {
            let last = bytes.len() - 1;
            bytes[last] ^= 0x40;
        }
        std::fs::write(to.join(e.file_name()), bytes).unwrap();
    }
}
