//! A bundle from a URL: the manifest first, then every file it lists at once,
//! through the Cache API (crate/js/bundle-loader.js does the fetching, caching and
//! the platform's SHA-256). Each file's checksum is checked once: by the loader
//! when it downloads it, or here when the platform has no `crypto.subtle`.

use super::js_error;
use crate::pipeline::bundle::{BundleManifest, BUNDLE_FILES, BUNDLE_MANIFEST};
use crate::pipeline::SaladError;
use js_sys::{Array, Uint8Array};
use std::collections::{BTreeMap, BTreeSet};
use wasm_bindgen::prelude::*;
use wasm_bindgen::JsCast;

#[wasm_bindgen(module = "/js/bundle-loader.js")]
extern "C" {
    #[wasm_bindgen(js_name = fetchManifest, catch)]
    async fn fetch_manifest(base: &str, use_cache: bool) -> Result<JsValue, JsValue>;
    #[wasm_bindgen(js_name = fetchFiles, catch)]
    async fn fetch_files(base: &str, list: &Array, use_cache: bool, on_progress: &JsValue) -> Result<JsValue, JsValue>;
    #[wasm_bindgen(js_name = storeFiles, catch)]
    async fn store_files(base: &str, manifest: &Uint8Array, list: &Array, files: &JsValue) -> Result<JsValue, JsValue>;
    #[wasm_bindgen(js_name = clearCache, catch)]
    pub(super) async fn clear_cache() -> Result<JsValue, JsValue>;
}

/// The bundle's files as downloaded (or read from the cache), with the names
/// whose checksum the loader already checked.
pub(super) struct Downloaded {
    pub files: BTreeMap<String, Vec<u8>>,
    pub verified: BTreeSet<String>,
    base: String,
    manifest: Uint8Array,
    list: Array,
    raw: JsValue,
}

/// Fetch the bundle at `base` (a folder URL ending in `/`).
pub(super) async fn fetch_bundle(base: &str, cache: bool, on_progress: &JsValue) -> Result<Downloaded, JsValue> {
    let manifest: Uint8Array = fetch_manifest(base, cache).await?.unchecked_into();
    let manifest_bytes = manifest.to_vec();
    let m = BundleManifest::from_json(&manifest_bytes).map_err(|e| js_error(e.to_string()))?;
    let list = Array::new();
    for n in BUNDLE_FILES {
        let e = m.files.get(n).ok_or_else(|| {
            js_error(SaladError::Argument(format!("{BUNDLE_MANIFEST} does not list {n}")).to_string())
        })?;
        list.push(&Array::of3(&n.into(), &(e.bytes as f64).into(), &e.sha256.as_str().into()));
    }
    let raw = fetch_files(base, &list, cache, on_progress).await?;
    let got: Array = raw.clone().unchecked_into();
    let mut files = BTreeMap::new();
    let mut verified = BTreeSet::new();
    files.insert(BUNDLE_MANIFEST.to_string(), manifest_bytes);
    for (i, n) in BUNDLE_FILES.iter().enumerate() {
        let entry: Array = got.get(i as u32).unchecked_into();
        let bytes: Uint8Array = entry.get(0).unchecked_into();
        files.insert(n.to_string(), bytes.to_vec());
        if entry.get(1).as_bool() == Some(true) {
            verified.insert(n.to_string());
        }
    }
    Ok(Downloaded { files, verified, base: base.to_string(), manifest, list, raw })
}

impl Downloaded {
    /// Keep the files for the next visit (and for a second worker).
    /// A full disk or a private window only costs the cache, so this never fails.
    pub async fn store(&self) {
        if let Err(e) = store_files(&self.base, &self.manifest, &self.list, &self.raw).await {
            web_sys::console::warn_1(
                &format!("the model files were not cached: {}", super::generator::describe(&e)).into(),
            );
        }
    }
}
