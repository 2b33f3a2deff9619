//! What a caller asks for, its limits, and what comes back.

use serde::{Deserialize, Serialize};

/// Limits shared by the CLI and the wasm API.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Limits {
    pub min_frames: usize,
    pub max_frames: usize,
    pub max_steps: usize,
    pub max_guidance: f64,
    /// The longest timeline or inpainting source (frames), made of windows of `max_frames`.
    #[serde(default = "default_max_long_frames")]
    pub max_long_frames: usize,
}

fn default_max_long_frames() -> usize {
    2400
}

impl Default for Limits {
    /// The trained range: HumanML3D's 40 to 196 frames (2 to 9.8 s at 20 fps);
    /// windows of it up to 120 s.
    fn default() -> Self {
        Limits {
            min_frames: 40,
            max_frames: 196,
            max_steps: 1000,
            max_guidance: 20.0,
            max_long_frames: default_max_long_frames(),
        }
    }
}

/// The guidance weight when none is given: the best of the ablation in
/// weights/MODEL_CARD.md for the shipped weights (the paper uses 7.5).
pub const DEFAULT_GUIDANCE: f64 = 5.5;

/// Share of the steps that keep the source's cross-attention in a word swap: the
/// paper's τ = 0.8·T, the official code's `src_proportion = 0.2`. The CLI, the wasm API,
/// the npm package and the page all default to it.
pub const DEFAULT_SOURCE_FRACTION: f64 = 0.2;

fn default_source_fraction() -> f64 {
    DEFAULT_SOURCE_FRACTION
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GenerateRequest {
    pub prompt: String,
    /// Motion length in frames at 20 fps, a multiple of 4.
    pub frames: usize,
    pub steps: usize,
    pub guidance: f64,
    pub seed: u64,
}

impl GenerateRequest {
    pub fn new(prompt: &str, frames: usize) -> Self {
        GenerateRequest { prompt: prompt.into(), frames, steps: 50, guidance: DEFAULT_GUIDANCE, seed: 0 }
    }
}

/// The four edits of SALAD, with their parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Edit {
    /// Swap words (same number of words); the source's cross-attention is
    /// used for the first `source_fraction` of the steps (τ = (1 − f)·T).
    WordSwap {
        target: String,
        #[serde(default = "default_source_fraction")]
        source_fraction: f64,
    },
    /// Extend the prompt; aligned tokens keep the source's maps.
    Refine { target: String },
    /// Scale the attention to one word of the prompt by `scale` in [−3, 3].
    Reweight { word: String, scale: f64 },
    /// Swap left and right: "lower" (legs), "upper" (arms) or "all".
    Mirror { mode: String },
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EditRequest {
    #[serde(flatten)]
    pub source: GenerateRequest,
    pub edit: Edit,
    /// Source temporal and skeletal self-attention is injected for this fraction of the steps.
    #[serde(default = "default_self_attn")]
    pub self_attn_fraction: f64,
}

fn default_self_attn() -> f64 {
    0.2
}

/// Cross-attention per body part, latent frame and word, averaged over
/// heads, layers and steps: `data[(part · frames + t) · words + w]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AttentionMap {
    pub words: Vec<String>,
    pub parts: Vec<String>,
    /// Latent frames (one per 4 motion frames).
    pub frames: usize,
    pub data: Vec<f32>,
}

/// A generated motion.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Motion {
    pub fps: f64,
    pub frames: usize,
    /// frames × 22 × [x, y, z], metres, Y up.
    pub joints: Vec<f32>,
    /// frames × 263 HumanML3D features (not normalised).
    pub features: Vec<f32>,
    pub attention: AttentionMap,
}

impl Motion {
    /// A motion of RAW features at 20 fps (a user's capture): its joints
    /// recovered from them, no attention maps.
    pub fn from_features(f: &crate::motion::Features) -> Motion {
        let joints = crate::motion::recover_from_ric(f, 22).iter().flatten().flatten().map(|&v| v as f32).collect();
        let attention = AttentionMap { words: vec![], parts: vec![], frames: 0, data: vec![] };
        Motion { fps: 20.0, frames: f.frames(), joints, features: f.data.clone(), attention }
    }

    pub fn poses(&self) -> Vec<Vec<[f64; 3]>> {
        self.joints.chunks(66).map(|f| f.chunks(3).map(|c| [c[0] as f64, c[1] as f64, c[2] as f64]).collect()).collect()
    }
}
