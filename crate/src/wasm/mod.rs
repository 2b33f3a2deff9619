//! The browser API (wasm32 only): [`generator::Generator`] loads a model bundle
//! and generates or edits motions asynchronously on WebGPU or the CPU; the free
//! functions export a motion as BVH, JSON or `.npy`; [`crate::render::scene`]
//! draws motions on a WebGL2 canvas.
//!
//! Every failure reaches JavaScript as an `Error` with a message; nothing
//! panics on bad input, and the panic hook prints any bug to the console.

// The `view` build (the page's module) keeps the renderer and the motion exports only.
#[cfg(not(feature = "view"))]
mod download;
#[cfg(not(feature = "view"))]
pub mod edits;
#[cfg(not(feature = "view"))]
pub mod engine;
#[cfg(not(feature = "view"))]
pub mod generator;
pub mod motion_js;

use wasm_bindgen::prelude::*;

/// A list of strings as JavaScript gets it (`string[]`).
pub type Words = Vec<String>;

#[wasm_bindgen(start)]
pub fn start() {
    console_error_panic_hook::set_once();
}

/// A JavaScript `Error` with this message.
pub(crate) fn js_error(msg: impl AsRef<str>) -> JsValue {
    js_sys::Error::new(msg.as_ref()).into()
}

/// A JavaScript `Error` named `AbortError` (what `fetch` throws when aborted).
#[cfg(not(feature = "view"))]
pub(crate) fn abort_error() -> JsValue {
    let e = js_sys::Error::new("cancelled");
    e.set_name("AbortError");
    e.into()
}

/// `globalThis[name]`, whether in a page, a worker or Node.
#[cfg(not(feature = "view"))]
pub(crate) fn global_get(name: &str) -> JsValue {
    js_sys::Reflect::get(&js_sys::global(), &JsValue::from_str(name)).unwrap_or(JsValue::UNDEFINED)
}

/// Let the event loop run (timers, messages, cancel buttons) before going on.
#[cfg(not(feature = "view"))]
pub(crate) async fn yield_now() {
    let p = js_sys::Promise::new(&mut |resolve, _| {
        let set_timeout = global_get("setTimeout");
        match set_timeout.dyn_ref::<js_sys::Function>() {
            Some(f) => {
                let _ = f.call2(&JsValue::NULL, &resolve, &JsValue::from(0));
            }
            None => {
                let _ = resolve.call0(&JsValue::NULL);
            }
        }
    });
    let _ = wasm_bindgen_futures::JsFuture::from(p).await;
}
