//! Text to motion: the text encoder, the denoiser with classifier-free
//! guidance under DDIM, and the VAE decoder, with SALAD's zero-shot edits.

pub mod bundle;
mod edit;
pub mod inpaint;
mod inpaint_long;
mod invert;
pub mod request;
mod sample;
pub mod timeline;

pub use edit::{word_tokens, EditJob};
pub use inpaint::{InpaintRequest, Keep};
pub use inpaint_long::{window_spans, InpaintJob};
pub use invert::InvertJob;
pub use request::{
    AttentionMap, Edit, EditRequest, GenerateRequest, Limits, Motion, DEFAULT_GUIDANCE, DEFAULT_SOURCE_FRACTION,
};
pub use sample::{initial_noise, GenerateJob, Job, Latents, Progress, SplitStep};
pub use timeline::{Segment, TimelineRequest};

use crate::denoiser::Denoiser;
use crate::diffusion::NoiseSchedule;
use crate::motion::normalize::Normalizer;
use crate::motion::{lock_feet, recover_from_ric, Features};
use crate::skeleton::HUMANML3D_TOPOLOGY;
use crate::text::{TextEncoder, TextError, Tokens};
use crate::vae::{Vae, VaeError};
use crate::HUMANML3D;
use burn::tensor::{Device, Tensor, TensorData};

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SaladError {
    #[error("{0}")]
    Prompt(#[from] TextError),
    #[error("{0}")]
    Argument(String),
    #[error("{0}")]
    Model(#[from] VaeError),
    #[error("cancelled")]
    Cancelled,
    /// A file that could not be written or read, with the system's reason.
    #[error("{}: {message}", path.display())]
    File { path: std::path::PathBuf, message: String },
}

/// The whole model on one device.
pub struct Salad {
    pub vae: Vae,
    pub denoiser: Denoiser,
    pub text: TextEncoder,
    pub normalizer: Normalizer,
    pub schedule: NoiseSchedule,
    pub limits: Limits,
    /// Hold planted feet in place after decoding ([`crate::motion::foot_lock`]); on unless a caller turns it off.
    pub foot_lock: bool,
}

impl Salad {
    pub fn device(&self) -> Device {
        self.text.device().clone()
    }

    /// Every argument checked before any work, with a message a user understands.
    pub fn check(&self, r: &GenerateRequest) -> Result<(), SaladError> {
        let l = &self.limits;
        let bad = |m: String| Err(SaladError::Argument(m));
        if !r.frames.is_multiple_of(4) {
            return bad(format!("the length must be a multiple of 4 frames, got {}", r.frames));
        }
        if r.frames < l.min_frames || r.frames > l.max_frames {
            return bad(format!(
                "the length must be between {} and {} frames ({:.1} to {:.1} s), got {}",
                l.min_frames,
                l.max_frames,
                l.min_frames as f64 / 20.0,
                l.max_frames as f64 / 20.0,
                r.frames
            ));
        }
        if r.steps == 0 || r.steps > l.max_steps {
            return bad(format!("steps must be between 1 and {}, got {}", l.max_steps, r.steps));
        }
        if !r.guidance.is_finite() || r.guidance < 0.0 || r.guidance > l.max_guidance {
            return bad(format!("guidance must be a number between 0 and {}, got {}", l.max_guidance, r.guidance));
        }
        Ok(())
    }

    /// Generate one motion.
    pub fn generate(&self, r: &GenerateRequest, progress: &mut dyn Progress) -> Result<Motion, SaladError> {
        let job = self.start_generate(r)?;
        let out = self.run(job, progress)?.pop().expect("one motion");
        self.finish(out)
    }

    /// Generate several motions in one batched job (shared steps and guidance);
    /// each equals its own `generate`, to float rounding.
    pub fn generate_batch(
        &self,
        rs: &[GenerateRequest],
        progress: &mut dyn Progress,
    ) -> Result<Vec<Motion>, SaladError> {
        let job = self.start_generate_batch(rs)?;
        self.run(job, progress)?.into_iter().map(|l| self.finish(l)).collect()
    }

    /// Latents to a motion, reading the device synchronously.
    pub fn finish(&self, l: Latents) -> Result<Motion, SaladError> {
        let x = self.vae.decode(l.z)?;
        let heat_dims = l.heat.dims();
        self.motion(host(x)?, &host(l.heat)?, heat_dims, &l.tokens)
    }

    /// The decoded, normalised features [1, N, 263] and the heat, read from
    /// the device by the caller, as a motion: denormalise, recover joints,
    /// words' attention maps.
    pub fn motion(
        &self,
        decoded: Vec<f32>,
        heat: &[f32],
        heat_dims: [usize; 2],
        tokens: &Tokens,
    ) -> Result<Motion, SaladError> {
        self.motion_with(decoded, heat, heat_dims, tokens, self.foot_lock)
    }

    /// [`Salad::motion`] with the foot lock chosen by the caller.
    pub fn motion_with(
        &self,
        decoded: Vec<f32>,
        heat: &[f32],
        heat_dims: [usize; 2],
        tokens: &Tokens,
        foot_lock: bool,
    ) -> Result<Motion, SaladError> {
        let dim = self.normalizer.dim();
        if decoded.is_empty() || !decoded.len().is_multiple_of(dim) {
            return Err(SaladError::Argument(format!(
                "decoded motion of {} values is not frames x {dim}",
                decoded.len()
            )));
        }
        let mut features = self.normalizer.denormalize(&Features { dim, data: decoded });
        if foot_lock {
            features = lock_feet(&HUMANML3D, &features);
        }
        let joints: Vec<f32> = recover_from_ric(&features, 22).iter().flatten().flatten().map(|&v| v as f32).collect();
        let attention = attention_map(heat, heat_dims, tokens, features.frames() / 4);
        Ok(Motion { fps: 20.0, frames: features.frames(), joints, features: features.data, attention })
    }
}

fn host<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>, SaladError> {
    t.into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .map_err(|e| SaladError::Argument(format!("reading a result from the device failed: {e:?}")))
}

/// Token heat [T·7, L] to word heat [7][T][W]: a word's map is the sum of its pieces'.
fn attention_map(h: &[f32], [rows, l]: [usize; 2], tokens: &Tokens, t: usize) -> AttentionMap {
    let words = tokens.words.clone();
    let w = words.len();
    let parts = HUMANML3D_TOPOLOGY.body_parts();
    let mut data = vec![0f32; parts.len() * t * w];
    for r in 0..rows.min(t * parts.len()).min(h.len() / l.max(1)) {
        let (frame, part) = (r / parts.len(), r % parts.len());
        for (k, word) in tokens.word_ids.iter().enumerate().take(l) {
            if let Some(word) = word {
                data[(part * t + frame) * w + *word as usize] += h[r * l + k];
            }
        }
    }
    AttentionMap { words, parts: parts.iter().map(|s| s.to_string()).collect(), frames: t, data }
}

/// A host vector as a 4-D tensor.
pub(crate) fn tensor_from(values: Vec<f32>, shape: [usize; 4], device: &Device) -> Tensor<4> {
    Tensor::from_data(TensorData::new(values, shape), device)
}

/// The motion as JSON: `fps`, `frames`, `joints` (frames × 22 × [x, y, z]),
/// and the attention maps with their words.
pub fn motion_json(m: &Motion) -> String {
    let joints: Vec<Vec<[f32; 3]>> =
        m.joints.chunks(66).map(|f| f.chunks(3).map(|c| [c[0], c[1], c[2]]).collect()).collect();
    serde_json::json!({ "fps": m.fps, "frames": m.frames, "joints": joints, "attention": m.attention }).to_string()
}
