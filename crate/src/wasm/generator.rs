//! `Generator`: the model in the browser.
//!
//! ```js
//! const g = await Generator.fromUrl("model/", { backend: "auto", onProgress: p => ... });
//! g.backend, g.backendReason;                       // "webgpu" | "cpu", and why
//! const m = await g.generate({ prompt: "a person walks forward", frames: 120, steps: 50, guidance: 5.5, seed: 1 },
//!                            (done, total) => { bar.value = done / total; });   // return false to cancel
//! const { source, edited } = await g.edit({ prompt, frames, seed, edit: { kind: "mirror", mode: "upper" } });
//! g.cancel();                                       // stops a running generate/edit (AbortError)
//! ```

use super::engine::{self, Ticker};
use super::motion_js::motion_to_js;
use super::{abort_error, global_get, js_error, yield_now};
use crate::pipeline::bundle::{BundleManifest, BUNDLE_FILES, BUNDLE_MANIFEST};
use crate::pipeline::{Edit, EditRequest, GenerateRequest, Salad, SaladError};
use burn::tensor::Device;
use js_sys::{Array, Function, Object, Reflect, Uint8Array};
use serde::Deserialize;
use std::cell::Cell;
use std::collections::BTreeMap;
use std::rc::Rc;
use wasm_bindgen::prelude::*;
use wasm_bindgen::JsCast;
use wasm_bindgen_futures::JsFuture;

pub(super) fn salad_error(e: SaladError) -> JsValue {
    match e {
        SaladError::Cancelled => abort_error(),
        e => js_error(e.to_string()),
    }
}

/// What generate() takes; missing settings get the defaults of the CLI.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct JsGenerate {
    prompt: String,
    frames: usize,
    #[serde(default = "default_steps")]
    steps: usize,
    #[serde(default = "default_guidance")]
    guidance: f64,
    #[serde(default)]
    seed: u64,
    /// Hold planted feet in place (default: on).
    foot_lock: Option<bool>,
}

/// What edit() takes: a generation request plus `edit`.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct JsEdit {
    prompt: String,
    frames: usize,
    #[serde(default = "default_steps")]
    steps: usize,
    #[serde(default = "default_guidance")]
    guidance: f64,
    #[serde(default)]
    seed: u64,
    edit: Edit,
    #[serde(default = "default_self_attn")]
    self_attn_fraction: f64,
    foot_lock: Option<bool>,
}

pub(super) fn default_steps() -> usize {
    50
}
pub(super) fn default_guidance() -> f64 {
    crate::pipeline::DEFAULT_GUIDANCE
}
fn default_self_attn() -> f64 {
    0.2
}

fn parse<T: for<'de> Deserialize<'de>>(v: JsValue, what: &str) -> Result<T, JsValue> {
    let allowed: &[&str] = if what == "edit" {
        &["prompt", "frames", "steps", "guidance", "seed", "foot_lock", "edit", "self_attn_fraction"]
    } else {
        &["prompt", "frames", "steps", "guidance", "seed", "foot_lock"]
    };
    parse_fields(v, what, allowed)
}

/// A request object with only the `allowed` keys, its counts checked, as `T`.
pub(super) fn parse_fields<T: for<'de> Deserialize<'de>>(
    v: JsValue,
    what: &str,
    allowed: &[&str],
) -> Result<T, JsValue> {
    if !v.is_object() {
        return Err(js_error(format!("{what} takes one object, e.g. {{ prompt: \"a person walks\", frames: 120 }}")));
    }
    // serde_wasm_bindgen lets unknown keys through: a typo ("sed") must not be ignored.
    for k in js_sys::Object::keys(v.unchecked_ref::<js_sys::Object>()).iter().filter_map(|k| k.as_string()) {
        if !allowed.contains(&k.as_str()) {
            return Err(js_error(format!(
                "bad {what} request: unknown field `{k}`, expected one of {}",
                allowed.join(", ")
            )));
        }
    }
    // serde's messages do not name the field of a bad number: check the counts first.
    for k in ["frames", "steps", "seed", "guidance"] {
        let x = prop(&v, k);
        if x.is_undefined() {
            continue;
        }
        let Some(n) = x.as_f64() else {
            return Err(js_error(format!(
                "{k} must be a number, got {}",
                x.as_string().map(|s| format!("{s:?}")).unwrap_or_else(|| format!("{x:?}"))
            )));
        };
        if k != "guidance" && (n < 0.0 || n.fract() != 0.0 || !n.is_finite()) {
            return Err(js_error(format!("{k} must be a whole number of at least 0, got {n}")));
        }
    }
    serde_wasm_bindgen::from_value(v).map_err(|e| js_error(format!("bad {what} request: {e}")))
}

pub(super) fn prop(o: &JsValue, k: &str) -> JsValue {
    if o.is_object() {
        Reflect::get(o, &JsValue::from_str(k)).unwrap_or(JsValue::UNDEFINED)
    } else {
        JsValue::UNDEFINED
    }
}

/// The CPU device: burn's ndarray or flex backend.
fn cpu_device(kind: &str) -> Result<Device, JsValue> {
    #[allow(deprecated)]
    match kind {
        "ndarray" => Ok(Device::ndarray()),
        "flex" => Ok(Device::flex()),
        k => Err(js_error(format!("cpu must be \"ndarray\" or \"flex\", not \"{k}\""))),
    }
}

/// WebGPU through burn's wgpu backend, or why not.
async fn webgpu() -> Result<Device, String> {
    let navigator = global_get("navigator");
    let gpu = prop(&navigator, "gpu");
    if gpu.is_undefined() || gpu.is_null() {
        return Err("this browser has no WebGPU (navigator.gpu is missing)".into());
    }
    let request = prop(&gpu, "requestAdapter")
        .dyn_into::<Function>()
        .map_err(|_| "navigator.gpu.requestAdapter is missing".to_string())?;
    let promise = request.call0(&gpu).map_err(|e| format!("requestAdapter failed: {e:?}"))?;
    let adapter =
        JsFuture::from(js_sys::Promise::from(promise)).await.map_err(|e| format!("requestAdapter failed: {e:?}"))?;
    if adapter.is_null() || adapter.is_undefined() {
        return Err("navigator.gpu gave no adapter (WebGPU is disabled or this GPU is not supported)".into());
    }
    Device::wgpu_options().init_async().await.map_err(|e| format!("WebGPU did not start: {e:?}"))
}

/// The device for `backend` ("auto", "webgpu" or "cpu"), its name and why.
async fn choose(backend: &str, cpu: &str) -> Result<(Device, String, String), JsValue> {
    match backend {
        "cpu" => Ok((cpu_device(cpu)?, "cpu".into(), format!("the CPU was asked for (burn {cpu} backend)"))),
        "webgpu" => match webgpu().await {
            Ok(d) => Ok((d, "webgpu".into(), "WebGPU was asked for and an adapter was found".into())),
            Err(why) => Err(js_error(format!("WebGPU is not available: {why}"))),
        },
        "auto" => match webgpu().await {
            Ok(d) => Ok((d, "webgpu".into(), "WebGPU is available (navigator.gpu gave an adapter)".into())),
            Err(why) => {
                Ok((cpu_device(cpu)?, "cpu".into(), format!("running on the CPU (burn {cpu} backend) because {why}")))
            }
        },
        b => Err(js_error(format!("backend must be \"auto\", \"webgpu\" or \"cpu\", not \"{b}\""))),
    }
}

struct Options {
    backend: String,
    cpu: String,
    on_progress: Option<Function>,
}

fn options(o: &JsValue) -> Result<Options, JsValue> {
    if !(o.is_undefined() || o.is_null() || o.is_object()) {
        return Err(js_error("options must be an object, e.g. { backend: \"cpu\" }"));
    }
    let text = |k: &str, d: &str| -> Result<String, JsValue> {
        let v = prop(o, k);
        if v.is_undefined() || v.is_null() {
            return Ok(d.into());
        }
        v.as_string().ok_or_else(|| js_error(format!("option {k} must be a string")))
    };
    let on_progress = match prop(o, "onProgress") {
        v if v.is_undefined() || v.is_null() => None,
        v => Some(v.dyn_into::<Function>().map_err(|_| js_error("option onProgress must be a function"))?),
    };
    Ok(Options { backend: text("backend", "auto")?, cpu: text("cpu", "ndarray")?, on_progress })
}

fn report(cb: &Option<Function>, fields: &[(&str, JsValue)]) {
    if let Some(cb) = cb {
        let o = Object::new();
        for (k, v) in fields {
            let _ = Reflect::set(&o, &JsValue::from_str(k), v);
        }
        let _ = cb.call1(&JsValue::NULL, &o);
    }
}

/// Bundle files from a `Map` or a plain object of name → Uint8Array / ArrayBuffer.
fn files_from_js(files: &JsValue) -> Result<BTreeMap<String, Vec<u8>>, JsValue> {
    let entries: Array = if let Some(m) = files.dyn_ref::<js_sys::Map>() {
        js_sys::try_iter(m)
            .ok()
            .flatten()
            .map(|it| it.filter_map(Result::ok).collect::<Array>())
            .unwrap_or_else(Array::new)
    } else if files.is_object() {
        Object::entries(files.unchecked_ref())
    } else {
        return Err(js_error("fromFiles takes a Map or an object of file name → Uint8Array"));
    };
    let mut out = BTreeMap::new();
    for e in entries.iter() {
        let e: Array = e.unchecked_into();
        let name = e.get(0).as_string().ok_or_else(|| js_error("file names must be strings"))?;
        let v = e.get(1);
        let bytes = if let Some(a) = v.dyn_ref::<Uint8Array>() {
            a.to_vec()
        } else if let Some(b) = v.dyn_ref::<js_sys::ArrayBuffer>() {
            Uint8Array::new(b).to_vec()
        } else {
            return Err(js_error(format!("the file {name} must be a Uint8Array or an ArrayBuffer")));
        };
        out.insert(name, bytes);
    }
    Ok(out)
}

/// GET `url` with the browser's cache; the body as bytes, streamed with progress.
async fn fetch_bytes(url: &str, mut on_chunk: impl FnMut(usize)) -> Result<Vec<u8>, String> {
    let fetch =
        global_get("fetch").dyn_into::<Function>().map_err(|_| "this environment has no fetch()".to_string())?;
    let resp = JsFuture::from(js_sys::Promise::from(
        fetch.call1(&JsValue::NULL, &JsValue::from_str(url)).map_err(|e| format!("{e:?}"))?,
    ))
    .await
    .map_err(|e| format!("could not download {url}: {}", describe(&e)))?;
    if !prop(&resp, "ok").as_bool().unwrap_or(false) {
        let status = prop(&resp, "status").as_f64().unwrap_or(0.0);
        return Err(format!("could not download {url}: the server answered {status}"));
    }
    let body = prop(&resp, "body");
    let get_reader = prop(&body, "getReader").dyn_into::<Function>();
    if let Ok(get_reader) = get_reader {
        let reader = get_reader.call0(&body).map_err(|e| describe(&e))?;
        let read = prop(&reader, "read").dyn_into::<Function>().map_err(|_| "bad stream reader".to_string())?;
        let mut out = Vec::new();
        loop {
            let chunk = JsFuture::from(js_sys::Promise::from(read.call0(&reader).map_err(|e| describe(&e))?))
                .await
                .map_err(|e| format!("the download of {url} broke off: {}", describe(&e)))?;
            if prop(&chunk, "done").as_bool().unwrap_or(true) {
                break;
            }
            let v: Uint8Array = prop(&chunk, "value").unchecked_into();
            let n = out.len();
            out.resize(n + v.length() as usize, 0);
            v.copy_to(&mut out[n..]);
            on_chunk(v.length() as usize);
        }
        Ok(out)
    } else {
        let ab = prop(&resp, "arrayBuffer").dyn_into::<Function>().map_err(|_| "bad response".to_string())?;
        let buf = JsFuture::from(js_sys::Promise::from(ab.call0(&resp).map_err(|e| describe(&e))?))
            .await
            .map_err(|e| describe(&e))?;
        let bytes = Uint8Array::new(&buf).to_vec();
        on_chunk(bytes.len());
        Ok(bytes)
    }
}

pub(super) fn describe(e: &JsValue) -> String {
    e.dyn_ref::<js_sys::Error>()
        .map(|e| String::from(e.message()))
        .or_else(|| e.as_string())
        .unwrap_or_else(|| format!("{e:?}"))
}

pub(super) struct Inner {
    pub(super) salad: Salad,
    backend: String,
    reason: String,
    webgpu: bool,
    busy: Cell<bool>,
    pub(super) cancel: Rc<Cell<bool>>,
}

/// Progress to JS after every step, then the event loop; cancel() or a false from the callback stops.
pub(super) struct JsTicker {
    pub(super) cb: Option<Function>,
    pub(super) cancel: Rc<Cell<bool>>,
}

impl Ticker for JsTicker {
    async fn tick(&mut self, done: usize, total: usize) -> Result<(), SaladError> {
        if let Some(cb) = &self.cb {
            let r = cb
                .call2(&JsValue::NULL, &JsValue::from(done as u32), &JsValue::from(total as u32))
                .map_err(|e| SaladError::Argument(format!("the progress callback threw: {}", describe(&e))))?;
            if r.as_bool() == Some(false) {
                return Err(SaladError::Cancelled);
            }
        }
        yield_now().await;
        if self.cancel.get() {
            return Err(SaladError::Cancelled);
        }
        Ok(())
    }
}

/// Marks the generator idle when a run ends, however it ends.
pub(super) struct Busy(Rc<Inner>);
impl Drop for Busy {
    fn drop(&mut self) {
        self.0.busy.set(false);
    }
}

pub(super) fn start(inner: &Rc<Inner>) -> Result<Busy, JsValue> {
    if inner.busy.get() {
        return Err(js_error("a generation is already running on this generator; wait for it or cancel() it"));
    }
    inner.busy.set(true);
    inner.cancel.set(false);
    Ok(Busy(inner.clone()))
}

pub(super) fn progress_fn(v: JsValue) -> Result<Option<Function>, JsValue> {
    if v.is_undefined() || v.is_null() {
        return Ok(None);
    }
    v.dyn_into::<Function>()
        .map(Some)
        .map_err(|_| js_error("the progress callback must be a function (done, total) => boolean | void"))
}

#[wasm_bindgen(typescript_custom_section)]
const TS_TYPES: &'static str = r#"
export interface GenerateRequest { prompt: string; frames: number; steps?: number; guidance?: number; seed?: number; foot_lock?: boolean; }
export type Edit =
  | { kind: "word_swap"; target: string; source_fraction?: number }
  | { kind: "refine"; target: string }
  | { kind: "reweight"; word: string; scale: number }
  | { kind: "mirror"; mode: "lower" | "upper" | "all" };
export interface EditRequest extends GenerateRequest { edit: Edit; self_attn_fraction?: number; }
export interface AttentionMap { words: string[]; parts: string[]; frames: number; data: Float32Array; }
export interface Motion { fps: number; frames: number; joints: Float32Array; features: Float32Array; attention: AttentionMap; }
export interface EditResult { source: Motion; edited: Motion; }
export interface LoadProgress { phase: "download" | "build"; file?: string; loaded?: number; total?: number; }
export interface GeneratorOptions { backend?: "auto" | "webgpu" | "cpu"; cpu?: "ndarray" | "flex"; onProgress?: (p: LoadProgress) => void; }
export interface Limits { min_frames: number; max_frames: number; max_steps: number; max_guidance: number; }
export type StepCallback = (done: number, total: number) => boolean | void;
export type BodyPart = "root" | "left_leg" | "right_leg" | "spine" | "left_arm" | "right_arm" | "head" | "legs" | "arms" | "lower" | "upper";
export interface Keep { frames?: [number, number][]; parts?: BodyPart[]; blend?: number; }
export interface InpaintRequest { prompt: string; source: Motion; keep: Keep; steps?: number; guidance?: number; seed?: number; foot_lock?: boolean; }
export interface Segment { prompt: string; start: number; end: number; }
export interface TimelineRequest { segments: Segment[]; steps?: number; guidance?: number; seed?: number; foot_lock?: boolean; }
"#;

#[wasm_bindgen]
pub struct Generator {
    pub(super) inner: Rc<Inner>,
}

impl Generator {
    async fn build(files: BTreeMap<String, Vec<u8>>, o: &Options) -> Result<Generator, JsValue> {
        let (device, backend, reason) = choose(&o.backend, &o.cpu).await?;
        report(&o.on_progress, &[("phase", "build".into())]);
        yield_now().await;
        let salad = Salad::from_files(&files, &device).map_err(salad_error)?;
        let webgpu = backend == "webgpu";
        Ok(Generator {
            inner: Rc::new(Inner {
                salad,
                backend,
                reason,
                webgpu,
                busy: Cell::new(false),
                cancel: Rc::new(Cell::new(false)),
            }),
        })
    }
}

#[wasm_bindgen]
impl Generator {
    /// A generator from the bundle's files: a `Map` or object of name → Uint8Array.
    /// Options: `{ backend: "auto" | "webgpu" | "cpu", cpu: "ndarray" | "flex", onProgress }`.
    #[wasm_bindgen(js_name = fromFiles)]
    pub async fn from_files(
        #[wasm_bindgen(
            unchecked_param_type = "Map<string, Uint8Array | ArrayBuffer> | Record<string, Uint8Array | ArrayBuffer>"
        )]
        files: JsValue,
        #[wasm_bindgen(unchecked_param_type = "GeneratorOptions | undefined")] options: JsValue,
    ) -> Result<Generator, JsValue> {
        let o = self::options(&options)?;
        let files = files_from_js(&files)?;
        Self::build(files, &o).await
    }

    /// A generator from a bundle served at `base_url` (a folder URL such as
    /// `"model/"`); files go through the browser's HTTP cache.
    /// `onProgress` receives `{ phase: "download", file, loaded, total }`, then `{ phase: "build" }`.
    #[wasm_bindgen(js_name = fromUrl)]
    pub async fn from_url(
        base_url: String,
        #[wasm_bindgen(unchecked_param_type = "GeneratorOptions | undefined")] options: JsValue,
    ) -> Result<Generator, JsValue> {
        let o = self::options(&options)?;
        let base = if base_url.is_empty() || base_url.ends_with('/') { base_url } else { format!("{base_url}/") };
        let manifest_bytes = fetch_bytes(&format!("{base}{BUNDLE_MANIFEST}"), |_| {}).await.map_err(js_error)?;
        let manifest = BundleManifest::from_json(&manifest_bytes).map_err(salad_error)?;
        let total: u64 = BUNDLE_FILES.iter().filter_map(|n| manifest.files.get(*n)).map(|e| e.bytes).sum();
        let mut files = BTreeMap::new();
        files.insert(BUNDLE_MANIFEST.to_string(), manifest_bytes);
        let loaded = Cell::new(0u64);
        for n in BUNDLE_FILES {
            let cb = &o.on_progress;
            let bytes = fetch_bytes(&format!("{base}{n}"), |k| {
                loaded.set(loaded.get() + k as u64);
                report(
                    cb,
                    &[
                        ("phase", "download".into()),
                        ("file", n.into()),
                        ("loaded", (loaded.get() as f64).into()),
                        ("total", (total as f64).into()),
                    ],
                );
            })
            .await
            .map_err(js_error)?;
            files.insert(n.to_string(), bytes);
        }
        Self::build(files, &o).await
    }

    /// "webgpu" or "cpu".
    #[wasm_bindgen(getter)]
    pub fn backend(&self) -> String {
        self.inner.backend.clone()
    }

    /// Why that backend was chosen, in words.
    #[wasm_bindgen(getter, js_name = backendReason)]
    pub fn backend_reason(&self) -> String {
        self.inner.reason.clone()
    }

    /// The model's limits: `{ min_frames, max_frames, max_steps, max_guidance }`.
    #[wasm_bindgen(getter, unchecked_return_type = "Limits")]
    pub fn limits(&self) -> JsValue {
        serde_wasm_bindgen::to_value(&self.inner.salad.limits).unwrap_or(JsValue::NULL)
    }

    /// The words of a prompt as the model sees them (for re-weighting).
    pub fn words(&self, prompt: String) -> Result<Vec<String>, JsValue> {
        Ok(self.inner.salad.text.tokenizer().encode(&prompt).map_err(|e| salad_error(e.into()))?.words)
    }

    /// Stop the running generate() or edit() after its current step; its promise rejects with an AbortError.
    pub fn cancel(&self) {
        self.inner.cancel.set(true);
    }

    /// Generate one motion: `{ prompt, frames, steps = 50, guidance = 5.5, seed = 0, foot_lock = true }`.
    /// `on_progress(done, total)` is called after every denoising step; returning `false` cancels.
    #[wasm_bindgen(unchecked_return_type = "Promise<Motion>")]
    pub fn generate(
        &self,
        #[wasm_bindgen(unchecked_param_type = "GenerateRequest")] request: JsValue,
        #[wasm_bindgen(unchecked_param_type = "StepCallback | undefined")] on_progress: JsValue,
    ) -> js_sys::Promise {
        let inner = self.inner.clone();
        wasm_bindgen_futures::future_to_promise(async move {
            let r: JsGenerate = parse(request, "generate")?;
            let cb = progress_fn(on_progress)?;
            let busy = start(&inner)?;
            let req = GenerateRequest {
                prompt: r.prompt,
                frames: r.frames,
                steps: r.steps,
                guidance: r.guidance,
                seed: r.seed,
            };
            let mut ticker = JsTicker { cb, cancel: inner.cancel.clone() };
            let _ = inner.webgpu;
            let lock = r.foot_lock.unwrap_or(inner.salad.foot_lock);
            let m = engine::generate(&inner.salad, &req, lock, &mut ticker).await.map_err(salad_error)?;
            drop(busy);
            Ok(motion_to_js(&m))
        })
    }

    /// Generate a motion and its edit from the same noise:
    /// `{ prompt, frames, steps, guidance, seed, edit: { kind: "word_swap", target, source_fraction }
    /// | { kind: "refine", target } | { kind: "reweight", word, scale } | { kind: "mirror", mode } }`.
    /// Resolves to `{ source, edited }`.
    #[wasm_bindgen(unchecked_return_type = "Promise<EditResult>")]
    pub fn edit(
        &self,
        #[wasm_bindgen(unchecked_param_type = "EditRequest")] request: JsValue,
        #[wasm_bindgen(unchecked_param_type = "StepCallback | undefined")] on_progress: JsValue,
    ) -> js_sys::Promise {
        let inner = self.inner.clone();
        wasm_bindgen_futures::future_to_promise(async move {
            let r: JsEdit = parse(request, "edit")?;
            let cb = progress_fn(on_progress)?;
            let busy = start(&inner)?;
            let req = EditRequest {
                source: GenerateRequest {
                    prompt: r.prompt,
                    frames: r.frames,
                    steps: r.steps,
                    guidance: r.guidance,
                    seed: r.seed,
                },
                edit: r.edit,
                self_attn_fraction: r.self_attn_fraction,
            };
            let mut ticker = JsTicker { cb, cancel: inner.cancel.clone() };
            let lock = r.foot_lock.unwrap_or(inner.salad.foot_lock);
            let (s, e) = engine::edit(&inner.salad, &req, lock, &mut ticker).await.map_err(salad_error)?;
            drop(busy);
            let o = Object::new();
            let _ = Reflect::set(&o, &"source".into(), &motion_to_js(&s));
            let _ = Reflect::set(&o, &"edited".into(), &motion_to_js(&e));
            Ok(o.into())
        })
    }
}
