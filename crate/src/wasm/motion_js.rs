//! Motions as JavaScript objects, and their exports.
//!
//! ```text
//! { fps: 20, frames, joints: Float32Array(frames·22·3), features: Float32Array(frames·263),
//!   attention: { words: string[], parts: string[], frames, data: Float32Array(parts·frames·words) } }
//! ```

use super::{js_error, Words};
use crate::pipeline::{AttentionMap, Motion};
use js_sys::{Array, Float32Array, Object, Reflect, Uint8Array};
use wasm_bindgen::prelude::*;

fn set(o: &Object, k: &str, v: &JsValue) {
    let _ = Reflect::set(o, &JsValue::from_str(k), v);
}

fn strings(v: &[String]) -> Array {
    v.iter().map(|s| JsValue::from_str(s)).collect()
}

pub fn motion_to_js(m: &Motion) -> JsValue {
    let o = Object::new();
    set(&o, "fps", &JsValue::from(m.fps));
    set(&o, "frames", &JsValue::from(m.frames as u32));
    set(&o, "joints", &Float32Array::from(m.joints.as_slice()).into());
    set(&o, "features", &Float32Array::from(m.features.as_slice()).into());
    let a = Object::new();
    set(&a, "words", &strings(&m.attention.words).into());
    set(&a, "parts", &strings(&m.attention.parts).into());
    set(&a, "frames", &JsValue::from(m.attention.frames as u32));
    set(&a, "data", &Float32Array::from(m.attention.data.as_slice()).into());
    set(&o, "attention", &a.into());
    o.into()
}

fn field(o: &JsValue, k: &str) -> Result<JsValue, JsValue> {
    if !o.is_object() {
        return Err(js_error("expected a motion object (what generate() returns)"));
    }
    let v = Reflect::get(o, &JsValue::from_str(k)).unwrap_or(JsValue::UNDEFINED);
    if v.is_undefined() || v.is_null() {
        return Err(js_error(format!("the motion has no field \"{k}\"")));
    }
    Ok(v)
}

fn number(o: &JsValue, k: &str) -> Result<f64, JsValue> {
    field(o, k)?
        .as_f64()
        .filter(|v| v.is_finite())
        .ok_or_else(|| js_error(format!("the motion's \"{k}\" is not a number")))
}

fn floats(o: &JsValue, k: &str) -> Result<Vec<f32>, JsValue> {
    let v = field(o, k)?;
    if let Some(a) = v.dyn_ref::<Float32Array>() {
        return Ok(a.to_vec());
    }
    if let Some(a) = v.dyn_ref::<Array>() {
        return a
            .iter()
            .map(|x| {
                x.as_f64().map(|f| f as f32).ok_or_else(|| js_error(format!("the motion's \"{k}\" holds a non-number")))
            })
            .collect();
    }
    Err(js_error(format!("the motion's \"{k}\" is not a Float32Array")))
}

fn string_list(o: &JsValue, k: &str) -> Result<Words, JsValue> {
    let v = field(o, k)?;
    let a = v.dyn_ref::<Array>().ok_or_else(|| js_error(format!("\"{k}\" is not an array of strings")))?;
    a.iter().map(|x| x.as_string().ok_or_else(|| js_error(format!("\"{k}\" holds a non-string")))).collect()
}

/// A JS motion object back to a [`Motion`], checked.
pub fn motion_from_js(o: &JsValue) -> Result<Motion, JsValue> {
    let frames = number(o, "frames")?;
    if frames < 1.0 || frames.fract() != 0.0 {
        return Err(js_error("the motion's \"frames\" must be a positive whole number"));
    }
    let frames = frames as usize;
    let fps = number(o, "fps")?;
    if fps <= 0.0 {
        return Err(js_error("the motion's \"fps\" must be positive"));
    }
    let joints = floats(o, "joints")?;
    if joints.len() != frames * 66 {
        return Err(js_error(format!(
            "the motion has {} joint values, expected frames × 22 × 3 = {}",
            joints.len(),
            frames * 66
        )));
    }
    let features = match field(o, "features") {
        Ok(_) => floats(o, "features")?,
        Err(_) => Vec::new(),
    };
    let attention = match field(o, "attention") {
        Ok(a) => AttentionMap {
            words: string_list(&a, "words")?,
            parts: string_list(&a, "parts")?,
            frames: number(&a, "frames")? as usize,
            data: floats(&a, "data")?,
        },
        Err(_) => AttentionMap { words: vec![], parts: vec![], frames: 0, data: vec![] },
    };
    Ok(Motion { fps, frames, joints, features, attention })
}

/// The motion as BVH text (HumanML3D's 22-joint skeleton).
/// The largest BVH file `motionFromBvh` reads.
const MAX_BVH_BYTES: usize = 64 << 20;

/// A BVH file as a motion for `inpaint` and `reflect`: its bytes (plain or
/// gzip) or its text, of any rig `salad build-dataset` reads, retargeted to
/// the 22 joints, resampled to 20 fps and turned to face +Z, with its features
/// and no attention maps. `name` (the file's) is named in errors.
#[wasm_bindgen(js_name = motionFromBvh, unchecked_return_type = "Motion")]
pub fn motion_from_bvh(
    #[wasm_bindgen(unchecked_param_type = "Uint8Array | ArrayBuffer | string")] file: &JsValue,
    name: Option<String>,
) -> Result<JsValue, JsValue> {
    let name = name.unwrap_or_else(|| "the BVH file".into());
    let bytes = if let Some(text) = file.as_string() {
        text.into_bytes()
    } else if let Some(a) = file.dyn_ref::<Uint8Array>() {
        a.to_vec()
    } else if let Some(b) = file.dyn_ref::<js_sys::ArrayBuffer>() {
        Uint8Array::new(b).to_vec()
    } else {
        return Err(js_error("motionFromBvh takes the file's bytes (a Uint8Array or ArrayBuffer) or its text"));
    };
    if bytes.len() > MAX_BVH_BYTES {
        let mb = bytes.len() >> 20;
        return Err(js_error(format!(
            "{name}: {mb} MB, more than the {} MB a BVH file may have here",
            MAX_BVH_BYTES >> 20
        )));
    }
    let f = crate::data::convert::bvh_bytes_features(&bytes, &name).map_err(|e| js_error(e.to_string()))?;
    Ok(motion_to_js(&Motion::from_features(&f)))
}

#[wasm_bindgen(js_name = toBvh)]
pub fn to_bvh(#[wasm_bindgen(unchecked_param_type = "Motion")] motion: &JsValue) -> Result<String, JsValue> {
    let m = motion_from_js(motion)?;
    crate::bvh::write_bvh(&crate::HUMANML3D, &m.poses(), m.fps).map_err(|e| js_error(e.to_string()))
}

/// The motion as binary glTF (`.glb`): the skeleton as a skin, the motion as
/// an animation and a stick figure bound to it (Blender, Unity, three.js).
#[wasm_bindgen(js_name = toGlb)]
pub fn to_glb(#[wasm_bindgen(unchecked_param_type = "Motion")] motion: &JsValue) -> Result<Uint8Array, JsValue> {
    let m = motion_from_js(motion)?;
    let bytes = crate::bvh::write_glb(&crate::HUMANML3D, &m.poses(), m.fps).map_err(|e| js_error(e.to_string()))?;
    Ok(Uint8Array::from(bytes.as_slice()))
}

/// The motion as JSON: fps, frames, joints (frames × 22 × [x, y, z]) and the attention maps.
#[wasm_bindgen(js_name = toJson)]
pub fn to_json(#[wasm_bindgen(unchecked_param_type = "Motion")] motion: &JsValue) -> Result<String, JsValue> {
    Ok(crate::pipeline::motion_json(&motion_from_js(motion)?))
}

/// The motion as `.npy` bytes: `"features"` (frames × 263, HumanML3D's
/// new_joint_vecs; the default) or `"joints"` (frames × 22 × 3).
#[wasm_bindgen(js_name = toNpy)]
pub fn to_npy(
    #[wasm_bindgen(unchecked_param_type = "Motion")] motion: &JsValue,
    what: Option<String>,
) -> Result<Uint8Array, JsValue> {
    let m = motion_from_js(motion)?;
    let bytes = match what.as_deref().unwrap_or("features") {
        "features" => {
            if m.features.is_empty() || m.features.len() % m.frames != 0 {
                return Err(js_error("the motion has no features to export"));
            }
            crate::data::npy::to_bytes(&[m.frames, m.features.len() / m.frames], &m.features)
        }
        "joints" => crate::data::npy::to_bytes(&[m.frames, 22, 3], &m.joints),
        other => return Err(js_error(format!("toNpy exports \"features\" or \"joints\", not \"{other}\""))),
    };
    Ok(Uint8Array::from(bytes.as_slice()))
}
