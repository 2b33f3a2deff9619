//! Rendering: PNG stick-figure strips (native, feature "cli") and the
//! three-d WebGL2 scene of the page (wasm32).

#[cfg(target_arch = "wasm32")]
pub mod scene;
#[cfg(all(feature = "cli", not(target_arch = "wasm32")))]
pub mod strip;
