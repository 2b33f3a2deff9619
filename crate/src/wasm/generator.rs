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

use super::download;
use super::engine::{self, Ticker};
use super::motion_js::{motion_from_js, motion_to_js};
use super::{abort_error, global_get, js_error, yield_now, Words};
use crate::pipeline::{Edit, EditRequest, GenerateRequest, Motion, Salad, SaladError};
use burn::tensor::Device;
use js_sys::{Array, Function, Object, Reflect, Uint8Array};
use serde::Deserialize;
use std::cell::Cell;
use std::collections::{BTreeMap, BTreeSet};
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
    /// Absent when a source motion gives the length.
    frames: Option<usize>,
    /// Read separately (a motion object of typed arrays).
    #[allow(dead_code)]
    source: Option<serde::de::IgnoredAny>,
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
        &["prompt", "frames", "steps", "guidance", "seed", "foot_lock", "edit", "self_attn_fraction", "source"]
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

/// Why WebGPU cannot be used.
#[derive(Debug, thiserror::Error)]
enum NoWebGpu {
    #[error("this browser has no WebGPU (navigator.gpu is missing)")]
    Missing,
    #[error("navigator.gpu.requestAdapter is missing")]
    NoRequestAdapter,
    #[error("requestAdapter failed: {0}")]
    RequestFailed(String),
    #[error("navigator.gpu gave no adapter (WebGPU is disabled or this GPU is not supported)")]
    NoAdapter,
    #[error("WebGPU did not start: {0}")]
    Init(String),
}

/// WebGPU through burn's wgpu backend, or why not.
async fn webgpu() -> Result<Device, NoWebGpu> {
    let navigator = global_get("navigator");
    let gpu = prop(&navigator, "gpu");
    if gpu.is_undefined() || gpu.is_null() {
        return Err(NoWebGpu::Missing);
    }
    let request = prop(&gpu, "requestAdapter").dyn_into::<Function>().map_err(|_| NoWebGpu::NoRequestAdapter)?;
    let promise = request.call0(&gpu).map_err(|e| NoWebGpu::RequestFailed(format!("{e:?}")))?;
    let adapter =
        JsFuture::from(js_sys::Promise::from(promise)).await.map_err(|e| NoWebGpu::RequestFailed(format!("{e:?}")))?;
    if adapter.is_null() || adapter.is_undefined() {
        return Err(NoWebGpu::NoAdapter);
    }
    Device::wgpu_options().init_async().await.map_err(|e| NoWebGpu::Init(format!("{e:?}")))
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
    cache: bool,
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
    let cache = match prop(o, "cache") {
        v if v.is_undefined() || v.is_null() => true,
        v => v.as_bool().ok_or_else(|| js_error("option cache must be true or false"))?,
    };
    Ok(Options { backend: text("backend", "auto")?, cpu: text("cpu", "ndarray")?, cache, on_progress })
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
        js_sys::try_iter(m).ok().flatten().map(|it| it.filter_map(Result::ok).collect::<Array>()).unwrap_or_default()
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
    busy: Cell<bool>,
    /// The empty prompt's conditioning for the last row lengths unconditionalVelocity saw.
    unconditional: std::cell::RefCell<Option<(Vec<usize>, crate::denoiser::Conditioning)>>,
    pub(super) cancel: Rc<Cell<bool>>,
}

/// Progress to JS after every step, then the event loop; cancel(), an aborted
/// `AbortSignal` or a false from the callback stops.
pub(super) struct JsTicker {
    cb: Option<Function>,
    cancel: Rc<Cell<bool>>,
    signal: Option<JsValue>,
}

fn aborted(signal: &JsValue) -> bool {
    prop(signal, "aborted").as_bool() == Some(true)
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
        if self.cancel.get() || self.signal.as_ref().is_some_and(aborted) {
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

/// The second argument of generate/edit/inpaint/timeline: a progress callback, or
/// `{ onProgress, signal }` with an `AbortSignal` (aborting it rejects the run
/// with an AbortError, as cancel() does; one aborted already rejects at once).
pub(super) fn ticker(inner: &Inner, v: JsValue) -> Result<JsTicker, JsValue> {
    let none = |v: &JsValue| v.is_undefined() || v.is_null();
    let (cb, signal) = if none(&v) {
        (JsValue::UNDEFINED, JsValue::UNDEFINED)
    } else if v.is_function() {
        (v, JsValue::UNDEFINED)
    } else if v.is_object() {
        (prop(&v, "onProgress"), prop(&v, "signal"))
    } else {
        return Err(js_error(
            "the second argument must be a progress callback (done, total) => boolean | void, or { onProgress, signal }",
        ));
    };
    let cb = match cb {
        cb if none(&cb) => None,
        cb => Some(
            cb.dyn_into::<Function>()
                .map_err(|_| js_error("the progress callback must be a function (done, total) => boolean | void"))?,
        ),
    };
    let signal = match signal {
        s if none(&s) => None,
        s if prop(&s, "aborted").as_bool().is_some() => Some(s),
        _ => return Err(js_error("signal must be an AbortSignal")),
    };
    if signal.as_ref().is_some_and(aborted) {
        return Err(abort_error());
    }
    Ok(JsTicker { cb, cancel: inner.cancel.clone(), signal })
}

/// generate and generateBatch: one batched job (the first request's foot lock for all).
async fn generate_all(inner: &Rc<Inner>, rs: Vec<JsGenerate>, options: JsValue) -> Result<Vec<Motion>, JsValue> {
    let lock = rs.first().and_then(|r| r.foot_lock).unwrap_or(inner.salad.foot_lock);
    let reqs: Vec<GenerateRequest> = rs
        .into_iter()
        .map(|r| GenerateRequest {
            prompt: r.prompt,
            frames: r.frames,
            steps: r.steps,
            guidance: r.guidance,
            seed: r.seed,
        })
        .collect();
    let split = unconditional_fn(&options)?;
    let mut ticker = ticker(inner, options)?;
    let busy = start(inner)?;
    let ms = engine::generate(&inner.salad, &reqs, lock, &mut ticker, split.as_ref()).await.map_err(salad_error)?;
    drop(busy);
    Ok(ms)
}

/// The most motions one generateBatch makes (memory and time grow with it).
const MAX_BATCH: u32 = 8;

/// `{ unconditional }` of the run options: the other worker's half of guidance.
pub(super) fn unconditional_fn(options: &JsValue) -> Result<Option<Function>, JsValue> {
    if !options.is_object() || options.is_function() {
        return Ok(None);
    }
    match prop(options, "unconditional") {
        f if f.is_undefined() || f.is_null() => Ok(None),
        f => f.dyn_into::<Function>().map(Some).map_err(|_| {
            js_error("option unconditional must be a function (z, dims, t, frames) => Promise<Float32Array>")
        }),
    }
}

#[wasm_bindgen(typescript_custom_section)]
const TS_TYPES: &'static str = r#"
export interface GenerateRequest { prompt: string; frames: number; steps?: number; guidance?: number; seed?: number; foot_lock?: boolean; }
export type Edit =
  | { kind: "word_swap"; target: string; source_fraction?: number }
  | { kind: "refine"; target: string }
  | { kind: "reweight"; word: string; scale: number }
  | { kind: "mirror"; mode: "lower" | "upper" | "all" };
export interface EditRequest extends Omit<GenerateRequest, "frames"> {
  /** The length to generate; absent when `source` is given. */
  frames?: number;
  edit: Edit;
  self_attn_fraction?: number;
  /** A motion to edit instead of a generation (one with features, e.g. from motionFromBvh, at most
   *  max_frames long): inverted by DDIM under `prompt`, which should describe it. */
  source?: Motion;
}
export interface AttentionMap { words: string[]; parts: string[]; frames: number; data: Float32Array; }
export interface Motion { fps: number; frames: number; joints: Float32Array; features: Float32Array; attention: AttentionMap; }
export interface EditResult { source: Motion; edited: Motion; }
export interface LoadProgress { phase: "download" | "build"; file?: string; loaded?: number; total?: number; cached?: boolean; backend?: "webgpu" | "cpu"; }
export interface GeneratorOptions { backend?: "auto" | "webgpu" | "cpu"; cpu?: "ndarray" | "flex"; cache?: boolean; onProgress?: (p: LoadProgress) => void; }
export interface Limits { min_frames: number; max_frames: number; max_steps: number; max_guidance: number; max_long_frames: number; }
export type StepCallback = (done: number, total: number) => boolean | void;
export interface RunOptions {
  onProgress?: StepCallback; signal?: AbortSignal;
  /** generate, generateBatch, inpaint and timeline: each step's unconditional branch from elsewhere (salad-web/worker's second worker, Generator.unconditionalVelocity). */
  unconditional?: (z: Float32Array, dims: number[], t: number, frames: Uint32Array) => Promise<Float32Array>;
}
export type BodyPart = "root" | "left_leg" | "right_leg" | "spine" | "left_arm" | "right_arm" | "head" | "legs" | "arms" | "lower" | "upper";
export interface Keep { frames?: [number, number][]; parts?: BodyPart[]; blend?: number; resample?: number; }
export interface InpaintRequest { prompt: string; source: Motion; keep: Keep; steps?: number; guidance?: number; seed?: number; foot_lock?: boolean; }
export interface Segment { prompt: string; start: number; end: number; }
export interface TimelineRequest { segments: Segment[]; steps?: number; guidance?: number; seed?: number; foot_lock?: boolean; }
"#;

#[wasm_bindgen]
pub struct Generator {
    pub(super) inner: Rc<Inner>,
}

impl Generator {
    async fn build(
        files: BTreeMap<String, Vec<u8>>,
        checked: &BTreeSet<String>,
        o: &Options,
    ) -> Result<Generator, JsValue> {
        let (device, backend, reason) = choose(&o.backend, &o.cpu).await?;
        report(&o.on_progress, &[("phase", "build".into()), ("backend", backend.as_str().into())]);
        yield_now().await;
        let salad = Salad::from_checked_files(&files, checked, &device).map_err(salad_error)?;
        Ok(Generator {
            inner: Rc::new(Inner {
                salad,
                backend,
                reason,
                busy: Cell::new(false),
                unconditional: Default::default(),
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
        #[wasm_bindgen(unchecked_optional_param_type = "GeneratorOptions")] options: Option<JsValue>,
    ) -> Result<Generator, JsValue> {
        let o = self::options(&options.unwrap_or(JsValue::UNDEFINED))?;
        let files = files_from_js(&files)?;
        Self::build(files, &BTreeSet::new(), &o).await
    }

    /// A generator from a bundle served at `base_url` (a folder URL such as
    /// `"model/"`). The files download in parallel and, once their checksums hold,
    /// are kept in the Cache API under them (`cache: false` turns that off): a
    /// second visit reads them from disk, offline too, and a new bundle replaces the old.
    /// `onProgress` receives `{ phase: "download", file, loaded, total, cached }`, then
    /// `{ phase: "build", backend }` (the files are in the cache by then).
    #[wasm_bindgen(js_name = fromUrl)]
    pub async fn from_url(
        base_url: String,
        #[wasm_bindgen(unchecked_optional_param_type = "GeneratorOptions")] options: Option<JsValue>,
    ) -> Result<Generator, JsValue> {
        let o = self::options(&options.unwrap_or(JsValue::UNDEFINED))?;
        let base = if base_url.is_empty() || base_url.ends_with('/') { base_url } else { format!("{base_url}/") };
        let progress = o.on_progress.clone().map(JsValue::from).unwrap_or(JsValue::NULL);
        let mut got = download::fetch_bundle(&base, o.cache, &progress).await?;
        // Stored before the build, so salad-web/worker's second worker can read the
        // cache while this one builds (a first visit too).
        if o.cache {
            got.store().await;
        }
        let files = std::mem::take(&mut got.files);
        Self::build(files, &got.verified, &o).await
    }

    /// Delete every model file `fromUrl` has cached; resolves to whether there was a cache.
    #[wasm_bindgen(js_name = clearCache, unchecked_return_type = "Promise<boolean>")]
    pub async fn clear_cache() -> Result<JsValue, JsValue> {
        download::clear_cache().await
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

    /// The model's limits: `{ min_frames, max_frames, max_steps, max_guidance,
    /// max_long_frames }` (the last: the longest timeline or inpainting source).
    #[wasm_bindgen(getter, unchecked_return_type = "Limits")]
    pub fn limits(&self) -> JsValue {
        serde_wasm_bindgen::to_value(&self.inner.salad.limits).unwrap_or(JsValue::NULL)
    }

    /// The words of a prompt as the model sees them (for re-weighting).
    pub fn words(&self, prompt: String) -> Result<Words, JsValue> {
        Ok(self.inner.salad.text.tokenizer().encode(&prompt).map_err(|e| salad_error(e.into()))?.words)
    }

    /// The unconditional branch of one guided step, for a generator in another worker
    /// that passes `{ unconditional }` to generate(): latents `z` of shape `dims`
    /// ([B, T, 7, C]) at timestep `t`, rows of `frames` latent frames → the velocity.
    #[wasm_bindgen(js_name = unconditionalVelocity, unchecked_return_type = "Promise<Float32Array>")]
    pub fn unconditional_velocity(&self, z: Vec<f32>, dims: Vec<u32>, t: u32, frames: Vec<u32>) -> js_sys::Promise {
        let inner = self.inner.clone();
        wasm_bindgen_futures::future_to_promise(async move {
            let s = &inner.salad;
            let frames: Vec<usize> = frames.iter().map(|&f| f as usize).collect();
            let [b, t_max, p, c] = <[u32; 4]>::try_from(dims.as_slice())
                .map_err(|_| js_error(format!("dims must be [B, T, 7, C], got {dims:?}")))?
                .map(|d| d as usize);
            if z.len() != b * t_max * p * c {
                return Err(js_error(format!("z has {} values, dims {dims:?} need {}", z.len(), b * t_max * p * c)));
            }
            let v = {
                let mut cached = inner.unconditional.borrow_mut();
                if cached.as_ref().is_none_or(|(f, _)| *f != frames) {
                    *cached = Some((frames.clone(), s.unconditional(&frames).map_err(salad_error)?));
                }
                let cond = &cached.as_ref().expect("set above").1;
                let z =
                    burn::tensor::Tensor::from_data(burn::tensor::TensorData::new(z, [b, t_max, p, c]), &s.device());
                s.unconditional_velocity(z, t as usize, cond).map_err(salad_error)?
            };
            let v = v.into_data_async().await.map_err(|e| js_error(format!("reading the velocity failed: {e:?}")))?;
            let v = v.convert::<f32>().try_into_vec::<f32>().map_err(|e| js_error(format!("{e:?}")))?;
            Ok(js_sys::Float32Array::from(&v[..]).into())
        })
    }

    /// Stop the running generate() or edit() after its current step; its promise rejects with an AbortError.
    pub fn cancel(&self) {
        self.inner.cancel.set(true);
    }

    /// Generate one motion: `{ prompt, frames, steps = 50, guidance = 5.5, seed = 0, foot_lock = true }`.
    /// The second argument is `(done, total) => …`, called after every denoising
    /// step (returning `false` cancels), or `{ onProgress, signal }` with an `AbortSignal`.
    #[wasm_bindgen(unchecked_return_type = "Promise<Motion>")]
    pub fn generate(
        &self,
        #[wasm_bindgen(unchecked_param_type = "GenerateRequest")] request: JsValue,
        #[wasm_bindgen(unchecked_optional_param_type = "StepCallback | RunOptions")] on_progress: Option<JsValue>,
    ) -> js_sys::Promise {
        let inner = self.inner.clone();
        wasm_bindgen_futures::future_to_promise(async move {
            let r: JsGenerate = parse(request, "generate")?;
            let ms = generate_all(&inner, vec![r], on_progress.unwrap_or(JsValue::UNDEFINED)).await?;
            Ok(motion_to_js(&ms[0]))
        })
    }

    /// Several motions in one batch, e.g. four seeds of one prompt to pick from:
    /// `[{ prompt, frames, seed, … }, …]` sharing `steps` and `guidance` (prompts,
    /// lengths and seeds may differ; the first request's `foot_lock` holds for all).
    /// Each motion equals its own `generate`. Options as `generate`'s.
    #[wasm_bindgen(js_name = generateBatch, unchecked_return_type = "Promise<Motion[]>")]
    pub fn generate_batch(
        &self,
        #[wasm_bindgen(unchecked_param_type = "GenerateRequest[]")] requests: JsValue,
        #[wasm_bindgen(unchecked_optional_param_type = "StepCallback | RunOptions")] on_progress: Option<JsValue>,
    ) -> js_sys::Promise {
        let inner = self.inner.clone();
        wasm_bindgen_futures::future_to_promise(async move {
            let list: Array =
                requests.dyn_into().map_err(|_| js_error("generateBatch takes an array of generate requests"))?;
            if list.length() == 0 || list.length() > MAX_BATCH {
                return Err(js_error(format!("generateBatch takes 1 to {MAX_BATCH} requests, got {}", list.length())));
            }
            let mut rs = Vec::new();
            for (i, v) in list.iter().enumerate() {
                rs.push(parse(v, &format!("generateBatch (request {i})"))?);
            }
            let ms = generate_all(&inner, rs, on_progress.unwrap_or(JsValue::UNDEFINED)).await?;
            Ok(ms.iter().map(motion_to_js).collect::<Array>().into())
        })
    }

    /// Generate a motion and its edit from the same noise:
    /// `{ prompt, frames, steps, guidance, seed, edit: { kind: "word_swap", target, source_fraction }
    /// | { kind: "refine", target } | { kind: "reweight", word, scale } | { kind: "mirror", mode } }`.
    /// With `source` (a motion with features) instead of `frames`, that motion is
    /// edited: its latent inverted by DDIM under `prompt`, then edited from that
    /// noise (progress counts both passes). Resolves to `{ source, edited }`.
    #[wasm_bindgen(unchecked_return_type = "Promise<EditResult>")]
    pub fn edit(
        &self,
        #[wasm_bindgen(unchecked_param_type = "EditRequest")] request: JsValue,
        #[wasm_bindgen(unchecked_optional_param_type = "StepCallback | RunOptions")] on_progress: Option<JsValue>,
    ) -> js_sys::Promise {
        let inner = self.inner.clone();
        wasm_bindgen_futures::future_to_promise(async move {
            let source = prop(&request, "source");
            let source = match source.is_undefined() || source.is_null() {
                true => None,
                false => {
                    Some(motion_from_js(&source).map_err(|e| js_error(format!("edit's source: {}", describe(&e))))?)
                }
            };
            let r: JsEdit = parse(request, "edit")?;
            let s = &inner.salad;
            let (frames, z0) = match (&source, r.frames) {
                (None, Some(frames)) => (frames, None),
                (None, None) => return Err(js_error("edit needs frames (the length to generate) or a source motion")),
                (Some(_), Some(_)) => return Err(js_error("edit takes frames or a source motion, not both")),
                (Some(m), None) => {
                    let f = super::edits::source_features(m, s, "edit")?;
                    if f.frames() < s.limits.min_frames || f.frames() > s.limits.max_frames {
                        return Err(js_error(format!(
                            "edit's source has {} frames; an edit takes {} to {}",
                            m.frames, s.limits.min_frames, s.limits.max_frames
                        )));
                    }
                    (f.frames(), Some(s.encode(&f).map_err(salad_error)?))
                }
            };
            let mut ticker = ticker(&inner, on_progress.unwrap_or(JsValue::UNDEFINED))?;
            let busy = start(&inner)?;
            let req = EditRequest {
                source: GenerateRequest {
                    prompt: r.prompt,
                    frames,
                    steps: r.steps,
                    guidance: r.guidance,
                    seed: r.seed,
                },
                edit: r.edit,
                self_attn_fraction: r.self_attn_fraction,
            };
            let lock = r.foot_lock.unwrap_or(inner.salad.foot_lock);
            let (s, e) = match z0 {
                None => engine::edit(&inner.salad, &req, lock, &mut ticker).await,
                Some(z0) => engine::edit_inverted(&inner.salad, &req, z0, lock, &mut ticker).await,
            }
            .map_err(salad_error)?;
            drop(busy);
            let o = Object::new();
            let _ = Reflect::set(&o, &"source".into(), &motion_to_js(&s));
            let _ = Reflect::set(&o, &"edited".into(), &motion_to_js(&e));
            Ok(o.into())
        })
    }
}
