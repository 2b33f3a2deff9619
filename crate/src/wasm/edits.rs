//! The edits beyond the paper in the browser: inpainting a motion (one the
//! generator made, or any motion object with features), long motions from a
//! timeline, and the exact mirror.
//!
//! ```js
//! const walk = await g.generate({ prompt: "a person walks forward", frames: 120 });
//! const wave = await g.inpaint({ prompt: "a person walks and waves", source: walk, keep: { parts: ["lower"] } });
//! const long = await g.timeline({ segments: [{ prompt: "a person walks", start: 0, end: 6 },
//!                                             { prompt: "a person sits down", start: 6, end: 10 }] });
//! const mirrored = g.reflect(walk);
//! ```

use super::engine;
use super::generator::{
    default_guidance, default_steps, parse_fields, prop, salad_error, start, ticker, unconditional_fn, Generator, Inner,
};
use super::js_error;
use super::motion_js::{motion_from_js, motion_to_js};
use crate::motion::Features;
use crate::pipeline::{
    GenerateRequest, InpaintRequest, Keep, Motion, Salad, SaladError, Segment, SplitStep, TimelineRequest,
};
use serde::Deserialize;
use std::rc::Rc;
use wasm_bindgen::prelude::*;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct JsInpaint {
    prompt: String,
    keep: Keep,
    /// Read separately (a motion object of typed arrays).
    #[allow(dead_code)]
    source: serde::de::IgnoredAny,
    #[serde(default = "default_steps")]
    steps: usize,
    #[serde(default = "default_guidance")]
    guidance: f64,
    #[serde(default)]
    seed: u64,
    foot_lock: Option<bool>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct JsTimeline {
    segments: Vec<Segment>,
    #[serde(default = "default_steps")]
    steps: usize,
    #[serde(default = "default_guidance")]
    guidance: f64,
    #[serde(default)]
    seed: u64,
    foot_lock: Option<bool>,
}

/// The features of a source motion (`what` names the call in errors), cropped to
/// a multiple of 4 frames (the VAE's time step).
pub(super) fn source_features(m: &Motion, s: &Salad, what: &str) -> Result<Features, JsValue> {
    let dim = s.normalizer.dim();
    if m.features.len() != m.frames * dim {
        return Err(js_error(format!(
            "{what}'s source needs its features ({} × {dim} values), got {}",
            m.frames,
            m.features.len()
        )));
    }
    let frames = m.frames / 4 * 4;
    Ok(Features { dim, data: m.features[..frames * dim].to_vec() })
}

/// One motion from a job: the generator marked busy, progress after every step, and
/// guidance split over two workers with `{ unconditional }` as generate's.
async fn drive<J: SplitStep>(
    inner: &Rc<Inner>,
    options: JsValue,
    foot_lock: Option<bool>,
    job: impl FnOnce(&Salad) -> Result<J, SaladError>,
) -> Result<JsValue, JsValue> {
    let split = unconditional_fn(&options)?;
    let mut ticker = ticker(inner, options)?;
    let busy = start(inner)?;
    let s = &inner.salad;
    let job = job(s).map_err(salad_error)?;
    let lock = foot_lock.unwrap_or(s.foot_lock);
    let m = engine::run_one_split(s, job, lock, &mut ticker, split.as_ref()).await.map_err(salad_error)?;
    drop(busy);
    Ok(motion_to_js(&m))
}

#[wasm_bindgen]
impl Generator {
    /// Keep frames and body parts of `source` (a motion with `features`) and
    /// regenerate the rest under `prompt`: `{ prompt, source, keep: { frames:
    /// [[0, 40]], parts: ["legs", "root"], blend }, steps, guidance, seed,
    /// foot_lock }`. The motion has the source's length (cropped to a multiple of 4 frames).
    #[wasm_bindgen(unchecked_return_type = "Promise<Motion>")]
    pub fn inpaint(
        &self,
        #[wasm_bindgen(unchecked_param_type = "InpaintRequest")] request: JsValue,
        #[wasm_bindgen(unchecked_optional_param_type = "StepCallback | RunOptions")] on_progress: Option<JsValue>,
    ) -> js_sys::Promise {
        let inner = self.inner.clone();
        wasm_bindgen_futures::future_to_promise(async move {
            let source = motion_from_js(&prop(&request, "source"))
                .map_err(|e| js_error(format!("inpaint's source: {}", super::generator::describe(&e))))?;
            let allowed = ["prompt", "source", "keep", "steps", "guidance", "seed", "foot_lock"];
            let r: JsInpaint = parse_fields(request, "inpaint", &allowed)?;
            let features = source_features(&source, &inner.salad, "inpaint")?;
            let frames = features.frames();
            let longest = inner.salad.limits.max_long_frames;
            if frames > longest {
                // Refused before the VAE encodes all of it.
                return Err(js_error(format!("inpaint's source has {frames} frames; it takes at most {longest}")));
            }
            let generate =
                GenerateRequest { prompt: r.prompt, frames, steps: r.steps, guidance: r.guidance, seed: r.seed };
            let req = InpaintRequest { generate, keep: r.keep };
            drive(&inner, on_progress.unwrap_or(JsValue::UNDEFINED), r.foot_lock, |s| {
                s.start_inpaint(s.encode(&features)?, &req)
            })
            .await
        })
    }

    /// A long motion from a timeline: `{ segments: [{ prompt, start, end }, ...]
    /// (seconds, back to back, up to 120 s), steps, guidance, seed, foot_lock }`.
    /// `on_progress(done, total)` counts the steps of all windows.
    #[wasm_bindgen(unchecked_return_type = "Promise<Motion>")]
    pub fn timeline(
        &self,
        #[wasm_bindgen(unchecked_param_type = "TimelineRequest")] request: JsValue,
        #[wasm_bindgen(unchecked_optional_param_type = "StepCallback | RunOptions")] on_progress: Option<JsValue>,
    ) -> js_sys::Promise {
        let inner = self.inner.clone();
        wasm_bindgen_futures::future_to_promise(async move {
            let allowed = ["segments", "steps", "guidance", "seed", "foot_lock"];
            let r: JsTimeline = parse_fields(request, "timeline", &allowed)?;
            let req = TimelineRequest { segments: r.segments, steps: r.steps, guidance: r.guidance, seed: r.seed };
            drive(&inner, on_progress.unwrap_or(JsValue::UNDEFINED), r.foot_lock, |s| s.start_timeline(&req)).await
        })
    }

    /// The exact left-right mirror of a motion (with `features`), its attention maps' parts swapped.
    #[wasm_bindgen(unchecked_return_type = "Motion")]
    pub fn reflect(
        &self,
        #[wasm_bindgen(unchecked_param_type = "Motion")] motion: &JsValue,
    ) -> Result<JsValue, JsValue> {
        let m = motion_from_js(motion)?;
        Ok(motion_to_js(&self.inner.salad.reflect(&m).map_err(salad_error)?))
    }
}
