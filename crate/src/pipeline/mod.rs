//! Text to motion: the text encoder, the denoiser with classifier-free
//! guidance under DDIM, and the VAE decoder, with SALAD's zero-shot edits.

pub mod bundle;
mod edit;
pub mod request;
mod sample;

pub use request::{AttentionMap, Edit, EditRequest, GenerateRequest, Limits, Motion};
pub use sample::{initial_noise, Progress};

use crate::denoiser::Denoiser;
use crate::diffusion::{Ddim, NoiseSchedule};
use crate::motion::normalize::Normalizer;
use crate::motion::{recover_from_ric, Features};
use crate::skeleton::HUMANML3D_TOPOLOGY;
use crate::text::{TextEncoder, TextError, Tokens};
use crate::vae::{Vae, VaeError};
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
}

/// The whole model on one device.
pub struct Salad {
    pub vae: Vae,
    pub denoiser: Denoiser,
    pub text: TextEncoder,
    pub normalizer: Normalizer,
    pub schedule: NoiseSchedule,
    pub limits: Limits,
}

impl Salad {
    pub fn device(&self) -> Device {
        self.text.device().clone()
    }

    /// Every argument checked before any work, with a message a user understands.
    pub fn check(&self, r: &GenerateRequest) -> Result<(), SaladError> {
        let l = &self.limits;
        let bad = |m: String| Err(SaladError::Argument(m));
        if r.frames % 4 != 0 {
            return bad(format!("the length must be a multiple of 4 frames, got {}", r.frames));
        }
        if r.frames < l.min_frames || r.frames > l.max_frames {
            return bad(format!(
                "the length must be between {} and {} frames ({:.1} to {:.1} s), got {}",
                l.min_frames, l.max_frames, l.min_frames as f64 / 20.0, l.max_frames as f64 / 20.0, r.frames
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
        self.check(r)?;
        let tokens = self.text.tokenizer().encode(&r.prompt)?;
        let t = r.frames / 4;
        let noise = initial_noise(r.seed, t, self.vae.config.latent_dim, &self.device());
        let ddim = Ddim::new(self.schedule.clone(), r.steps).map_err(SaladError::Argument)?;
        let (z, heat) = self.sample(&ddim, noise, &tokens, r.guidance, progress)?;
        self.finish(z, heat, &tokens)
    }

    /// Latents to a motion: decode, denormalise, recover joints.
    fn finish(&self, z: Tensor<4>, heat: Tensor<2>, tokens: &Tokens) -> Result<Motion, SaladError> {
        let t = z.dims()[1];
        let x = self.vae.decode(z)?;
        let dim = self.normalizer.dim();
        let raw: Vec<f32> = x.into_data().try_to_vec::<f32>().map_err(|e| SaladError::Argument(format!("{e:?}")))?;
        let features = self.normalizer.denormalize(&Features { dim, data: raw });
        let joints: Vec<f32> = recover_from_ric(&features, 22).iter().flatten().flatten().map(|&v| v as f32).collect();
        let attention = attention_map(heat, tokens, t);
        Ok(Motion { fps: 20.0, frames: features.frames(), joints, features: features.data, attention })
    }
}

/// Token heat [T·7, L] to word heat [7][T][W]: a word's map is the sum of its pieces'.
fn attention_map(heat: Tensor<2>, tokens: &Tokens, t: usize) -> AttentionMap {
    let [rows, l] = heat.dims();
    let h: Vec<f32> = heat.into_data().try_to_vec::<f32>().unwrap_or_default();
    let words = tokens.words.clone();
    let w = words.len();
    let parts = HUMANML3D_TOPOLOGY.body_parts();
    let mut data = vec![0f32; parts.len() * t * w];
    for r in 0..rows.min(t * parts.len()) {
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
    let joints: Vec<Vec<[f32; 3]>> = m.joints.chunks(66).map(|f| f.chunks(3).map(|c| [c[0], c[1], c[2]]).collect()).collect();
    serde_json::json!({ "fps": m.fps, "frames": m.frames, "joints": joints, "attention": m.attention }).to_string()
}
