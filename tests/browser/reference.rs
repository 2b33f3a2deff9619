//! Native reference numbers for the browser parity test (tests/browser/main.rs):
//! a fixed-seed generation and edit on the bundle in build/model-random, run
//! with `Salad::generate` / `Salad::edit` on burn's ndarray backend, written to
//! target/browser-fixture/reference.json. The bundle's weights are random and
//! made per machine, so the fixture is made per run (tests/run.sh runs this
//! before the browser tests) and records the bundle's checksums.

#![cfg(not(target_arch = "wasm32"))]

use salad::pipeline::{Edit, EditRequest, GenerateRequest, Salad};
use std::path::Path;

#[test]
fn write_browser_reference() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let dir = root.join("build/model-random");
    if !dir.join("model.json").exists() {
        eprintln!("skipped: no bundle at {} (cargo run --release -p salad -- init-model)", dir.display());
        return;
    }
    #[allow(deprecated)]
    let dev = burn::tensor::Device::ndarray();
    let s = Salad::load_dir(&dir, &dev).expect("bundle loads");
    let req = GenerateRequest { prompt: "a person walks forward and waves".into(), frames: 40, steps: 4, guidance: 7.5, seed: 7 };
    let m = s.generate(&req, &mut |_: usize, _: usize| true).expect("generate");
    let er = EditRequest { source: req.clone(), edit: Edit::Mirror { mode: "upper".into() }, self_attn_fraction: 0.2 };
    let (src, ed) = s.edit(&er, &mut |_: usize, _: usize| true).expect("edit");
    let manifest: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("model.json")).unwrap()).unwrap();
    let out = serde_json::json!({
        "model": manifest["files"],
        "request": req,
        "edit": er,
        "generate": m,
        "edit_source": src,
        "edit_edited": ed,
    });
    let od = root.join("target/browser-fixture");
    std::fs::create_dir_all(&od).unwrap();
    std::fs::write(od.join("reference.json"), serde_json::to_vec(&out).unwrap()).unwrap();
    assert_eq!(m.frames, 40);
    assert_eq!(m.joints.len(), 40 * 66);
}
