//! SALAD's skeleto-temporal denoiser: latent tokens [B, T, 7, C] and text
//! token features in, the v-prediction out.

use super::attention::{AttentionController, MASKED};
use super::embedding::{positional_encoding, TimestepEmbedding};
use super::layer::{LayerConfig, Masks, StTransformerLayer};
use super::DenoiserError;
use burn::module::Module;
use burn::nn::{Dropout, DropoutConfig, LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DenoiserConfig {
    /// Channels of the VAE latent (per body part).
    pub latent_dim: usize,
    /// Transformer width D.
    pub dim: usize,
    pub heads: usize,
    pub ff_dim: usize,
    /// Layers of the skip transformer (odd: input half, middle, output half).
    pub layers: usize,
    pub dropout: f64,
    /// Width of the text encoder's token features.
    pub text_dim: usize,
}

impl DenoiserConfig {
    /// The paper's preset: D 256, 8 heads, FFN 1024, 5 layers, dropout 0.1.
    pub fn paper() -> Self {
        DenoiserConfig { latent_dim: 32, dim: 256, heads: 8, ff_dim: 1024, layers: 5, dropout: 0.1, text_dim: 384 }
    }

    /// The browser preset: half the width (a quarter of the FLOPs), same depth.
    pub fn web() -> Self {
        DenoiserConfig { dim: 128, heads: 4, ff_dim: 512, ..Self::paper() }
    }

    /// The preset trained on a 2-core CPU: a quarter of the web width, same
    /// depth, so a few thousand steps fit in an hour.
    pub fn small() -> Self {
        DenoiserConfig { dim: 64, heads: 4, ff_dim: 256, ..Self::paper() }
    }

    /// A preset by name: paper, web or small.
    pub fn preset(name: &str) -> Result<Self, DenoiserError> {
        match name {
            "paper" => Ok(Self::paper()),
            "web" => Ok(Self::web()),
            "small" => Ok(Self::small()),
            p => Err(DenoiserError::Config(format!("unknown preset {p:?}: use paper, web or small"))),
        }
    }

    pub fn validate(&self) -> Result<(), DenoiserError> {
        let bad = |m: String| Err(DenoiserError::Config(m));
        if self.layers % 2 != 1 {
            return bad(format!("the skip transformer needs an odd number of layers, got {}", self.layers));
        }
        if self.heads == 0 || !self.dim.is_multiple_of(self.heads) {
            return bad(format!("width {} is not divisible by {} heads", self.dim, self.heads));
        }
        Ok(())
    }

    /// Multiply-add FLOPs (2 per MAC) of one forward for one batch row of
    /// `frames` latent frames × 7 parts and `text_len` text tokens: the
    /// projections, attention scores and weighted sums, FFN, skips, input
    /// and output MLPs (norms, FiLM and softmax are left out, as in the
    /// reference count of shared/PERFORMANCE.md).
    pub fn matmul_flops(&self, frames: usize, text_len: usize) -> f64 {
        let (d, f, c) = (self.dim as f64, self.ff_dim as f64, self.latent_dim as f64);
        let (t, l, j) = (frames as f64, text_len as f64, 7.0);
        let n = t * j;
        let temporal = 4.0 * n * d * d + 2.0 * j * t * t * d;
        let skeletal = 4.0 * n * d * d + 2.0 * t * j * j * d;
        let cross = 2.0 * n * d * d + 2.0 * l * d * d + 2.0 * n * l * d;
        let ffn = 2.0 * n * d * f;
        let layers = self.layers as f64 * (temporal + skeletal + cross + ffn);
        let skips = (self.layers / 2) as f64 * n * 2.0 * d * d;
        let io = n * (c * d + d * d) + n * (d * d + d * c) + l * self.text_dim as f64 * d;
        2.0 * (layers + skips + io)
    }

    pub fn init(&self, device: &Device) -> Result<Denoiser, DenoiserError> {
        self.validate()?;
        let lc = LayerConfig { dim: self.dim, heads: self.heads, ff_dim: self.ff_dim, dropout: self.dropout };
        let half = self.layers / 2;
        let d = self.dim;
        Ok(Denoiser {
            input1: LinearConfig::new(self.latent_dim, d).init(device),
            input2: LinearConfig::new(d, d).init(device),
            timestep: TimestepEmbedding::new(d, device),
            word_emb: LinearConfig::new(self.text_dim, d).init(device),
            pos_dropout: DropoutConfig::new(self.dropout).init(),
            input_blocks: (0..half).map(|_| lc.init(device)).collect(),
            middle: lc.init(device),
            output_blocks: (0..half).map(|_| lc.init(device)).collect(),
            skips: (0..half).map(|_| LinearConfig::new(2 * d, d).init(device)).collect(),
            out_norm: LayerNormConfig::new(d).init(device),
            out1: LinearConfig::new(d, d).init(device),
            out2: LinearConfig::new(d, self.latent_dim).init(device),
        })
    }
}

#[derive(Module, Debug)]
pub struct Denoiser {
    pub input1: Linear,
    pub input2: Linear,
    pub timestep: TimestepEmbedding,
    pub word_emb: Linear,
    pub pos_dropout: Dropout,
    pub input_blocks: Vec<StTransformerLayer>,
    pub middle: StTransformerLayer,
    pub output_blocks: Vec<StTransformerLayer>,
    pub skips: Vec<Linear>,
    pub out_norm: LayerNorm,
    pub out1: Linear,
    pub out2: Linear,
}

/// The conditioning of one batch: text token features with their valid
/// lengths, and each motion's length in latent frames.
#[derive(Clone, Debug)]
pub struct Conditioning {
    /// [B, L, text_dim]
    pub text: Tensor<3>,
    pub text_lengths: Vec<usize>,
    pub motion_lengths: Vec<usize>,
}

/// Additive key-padding mask [rows · repeat, 1, 1, len] from valid lengths.
pub fn padding_mask(lengths: &[usize], len: usize, repeat: usize, device: &Device) -> Tensor<4> {
    let mut m = Vec::with_capacity(lengths.len() * repeat * len);
    for &l in lengths {
        for _ in 0..repeat {
            m.extend((0..len).map(|i| if i < l { 0.0 } else { MASKED }));
        }
    }
    Tensor::from_data(TensorData::new(m, [lengths.len() * repeat, 1, 1, len]), device)
}

impl Conditioning {
    /// Rows `start..start + len` of the batch.
    pub fn narrow(&self, start: usize, len: usize) -> Conditioning {
        Conditioning {
            text: self.text.clone().narrow(0, start, len),
            text_lengths: self.text_lengths[start..start + len].to_vec(),
            motion_lengths: self.motion_lengths[start..start + len].to_vec(),
        }
    }
}

impl Denoiser {
    /// v-prediction for latents `z` [B, T, 7, C] at diffusion timesteps `t` [B].
    pub fn forward(
        &self,
        z: Tensor<4>,
        t: &[usize],
        cond: &Conditioning,
        ctrl: &mut dyn AttentionController,
    ) -> Tensor<4> {
        #[cfg(not(target_arch = "wasm32"))]
        let (z, ctrl) = match self.forward_halves(z, t, cond, ctrl) {
            Ok(v) => return v,
            Err(back) => back,
        };
        self.forward_batch(z, t, cond, ctrl)
    }

    /// The guidance batch `[uncond × B, cond × B]` as two forwards side by
    /// side on a native CPU device (rayon's join): burn-flex runs its
    /// element-wise ops (norms, FiLM, softmax, residuals: about a third of a
    /// paper-preset forward) on one core, so one batch of 2B leaves the other
    /// cores idle between matmuls. No op mixes rows, so each row is computed
    /// as in the batch. Gives `z` back where the halves cannot run apart.
    #[cfg(not(target_arch = "wasm32"))]
    // The error hands the unconsumed input and controller back to the caller's one-batch path.
    #[allow(clippy::result_large_err)]
    fn forward_halves<'c>(
        &self,
        z: Tensor<4>,
        t: &[usize],
        cond: &Conditioning,
        ctrl: &'c mut dyn AttentionController,
    ) -> Result<Tensor<4>, (Tensor<4>, &'c mut dyn AttentionController)> {
        use super::attention::{NoControl, Watched};
        let b = z.dims()[0];
        let watched = ctrl.watched();
        let apart = b.is_multiple_of(2) && watched != Watched::All && rayon::current_num_threads() > 1;
        if !apart || !crate::nn::is_plain_cpu(&z.device()) {
            return Err((z, ctrl));
        }
        let h = b / 2;
        let (uncond, conditional) = (cond.narrow(0, h), cond.narrow(h, h));
        let (z0, z1) = (z.clone().narrow(0, 0, h), z.narrow(0, h, h));
        let mut none = NoControl;
        let ctrl1: &mut dyn AttentionController = if watched == Watched::CondHalf { ctrl } else { &mut none };
        let (v0, v1) = rayon::join(
            || self.forward_batch(z0, &t[..h], &uncond, &mut NoControl),
            || self.forward_batch(z1, &t[h..], &conditional, ctrl1),
        );
        Ok(Tensor::cat(vec![v0, v1], 0))
    }

    /// One forward of the whole batch, never split (a caller that runs one guidance branch).
    pub(crate) fn forward_batch(
        &self,
        z: Tensor<4>,
        t: &[usize],
        cond: &Conditioning,
        ctrl: &mut dyn AttentionController,
    ) -> Tensor<4> {
        let device = z.device();
        let [b, frames, parts, _] = z.dims();
        let x = self.input2.forward(relu(self.input1.forward(z)));
        let d = x.dims()[3];
        let emb = self.timestep.forward(t, &device);
        let memory = self.word_emb.forward(cond.text.clone());
        // Positions over the flattened t·7 + j index.
        let pe = positional_encoding(frames * parts, d, &device).reshape([1, frames, parts, d]);
        let mut x = self.pos_dropout.forward(x + pe);
        let masks = Masks {
            frames: Some(padding_mask(&cond.motion_lengths, frames, parts, &device)),
            text: Some(padding_mask(&cond.text_lengths, memory.dims()[1], 1, &device)),
        };
        assert_eq!(cond.motion_lengths.len(), b, "one motion length per batch row");
        let mut skips = Vec::with_capacity(self.input_blocks.len());
        let mut layer = 0;
        for block in &self.input_blocks {
            x = block.forward(x, memory.clone(), emb.clone(), &masks, layer, ctrl);
            skips.push(x.clone());
            layer += 1;
        }
        x = self.middle.forward(x, memory.clone(), emb.clone(), &masks, layer, ctrl);
        layer += 1;
        for (block, skip) in self.output_blocks.iter().zip(&self.skips) {
            let s = skips.pop().expect("one skip per output block");
            x = skip.forward(Tensor::cat(vec![x, s], 3));
            x = block.forward(x, memory.clone(), emb.clone(), &masks, layer, ctrl);
            layer += 1;
        }
        self.out2.forward(relu(self.out1.forward(self.out_norm.forward(x))))
    }

    pub fn num_layers(&self) -> usize {
        self.input_blocks.len() * 2 + 1
    }
}
