//! The page's own wasm module (`scripts/build-web.sh` writes it to
//! `web/pkg/salad_view*`): salad's renderer (`Renderer`) and motion exports
//! (`toBvh`, `toGlb`, `toJson`, `toNpy`, `motionFromBvh`), built with salad's
//! `view` feature, which leaves the model out. The page draws with it while the
//! model's module runs only in its workers, and loads 6 MB instead of 34 MB.
//! Natively the crate is empty.

// Links salad, whose `#[wasm_bindgen]` items are this module's exports.
#[cfg(target_arch = "wasm32")]
extern crate salad;
