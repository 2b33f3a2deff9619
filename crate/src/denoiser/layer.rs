//! One skeleto-temporal transformer layer: temporal self-attention,
//! skeletal self-attention, cross-attention to the text, feed-forward —
//! each pre-LayerNorm, FiLM-modulated by the timestep, then added back.

use super::attention::{AttentionController, AttnKind, AttnSite, MultiHeadAttention, MultiHeadAttentionConfig};
use crate::nn::gelu;
use burn::module::Module;
use burn::nn::{Dropout, DropoutConfig, LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::tensor::activation::silu;
use burn::tensor::{Device, Tensor};

/// FiLM from the timestep embedding: SiLU, Linear(D → 2D), out·(1 + scale) + shift.
#[derive(Module, Debug)]
pub struct Film {
    pub linear: Linear,
}

impl Film {
    fn new(dim: usize, device: &Device) -> Self {
        Film { linear: LinearConfig::new(dim, 2 * dim).init(device) }
    }

    /// `x` [B, T, J, D] modulated by `cond` [B, D].
    fn forward(&self, x: Tensor<4>, cond: Tensor<2>) -> Tensor<4> {
        let [b, d] = cond.dims();
        let ss = self.linear.forward(silu(cond)).reshape([b, 1, 1, 2 * d]);
        let mut parts = ss.chunk(2, 3);
        let shift = parts.pop().unwrap();
        let scale = parts.pop().unwrap();
        x * (scale + 1.0) + shift
    }
}

#[derive(Debug, Clone)]
pub struct LayerConfig {
    pub dim: usize,
    pub heads: usize,
    pub ff_dim: usize,
    pub dropout: f64,
}

#[derive(Module, Debug)]
pub struct StTransformerLayer {
    pub temp_norm: LayerNorm,
    pub temp_attn: MultiHeadAttention,
    pub temp_film: Film,
    pub skel_norm: LayerNorm,
    pub skel_attn: MultiHeadAttention,
    pub skel_film: Film,
    pub cross_norm: LayerNorm,
    pub memory_norm: LayerNorm,
    pub cross_attn: MultiHeadAttention,
    pub cross_film: Film,
    pub ffn_norm: LayerNorm,
    pub ffn1: Linear,
    pub ffn2: Linear,
    pub ffn_film: Film,
    pub dropout: Dropout,
}

impl LayerConfig {
    pub fn init(&self, device: &Device) -> StTransformerLayer {
        let ln = || LayerNormConfig::new(self.dim).init(device);
        let attn = || MultiHeadAttentionConfig { dim: self.dim, heads: self.heads, dropout: self.dropout }.init(device);
        let film = || Film::new(self.dim, device);
        StTransformerLayer {
            temp_norm: ln(),
            temp_attn: attn(),
            temp_film: film(),
            skel_norm: ln(),
            skel_attn: attn(),
            skel_film: film(),
            cross_norm: ln(),
            memory_norm: ln(),
            cross_attn: attn(),
            cross_film: film(),
            ffn_norm: ln(),
            ffn1: LinearConfig::new(self.dim, self.ff_dim).init(device),
            ffn2: LinearConfig::new(self.ff_dim, self.dim).init(device),
            ffn_film: film(),
            dropout: DropoutConfig::new(self.dropout).init(),
        }
    }
}

/// Additive masks of one forward: temporal keys [B·J, 1, 1, T], text keys [B, 1, 1, L].
#[derive(Clone, Debug)]
pub struct Masks {
    pub frames: Option<Tensor<4>>,
    pub text: Option<Tensor<4>>,
}

impl StTransformerLayer {
    pub fn forward(
        &self,
        x: Tensor<4>,
        memory: Tensor<3>,
        cond: Tensor<2>,
        masks: &Masks,
        layer: usize,
        ctrl: &mut dyn AttentionController,
    ) -> Tensor<4> {
        let [b, t, j, d] = x.dims();
        let site = |kind| AttnSite { kind, layer };

        // Temporal: body parts join the batch, attend over frames.
        let h = self.temp_norm.forward(x.clone()).swap_dims(1, 2).reshape([b * j, t, d]);
        let h = self.temp_attn.forward(h.clone(), h, masks.frames.clone(), site(AttnKind::Temporal), ctrl);
        let h = self.dropout.forward(h).reshape([b, j, t, d]).swap_dims(1, 2);
        let x = x + self.temp_film.forward(h, cond.clone());

        // Skeletal: frames join the batch, attend over the 7 body parts.
        let h = self.skel_norm.forward(x.clone()).reshape([b * t, j, d]);
        let h = self.skel_attn.forward(h.clone(), h, None, site(AttnKind::Skeletal), ctrl);
        let h = self.dropout.forward(h).reshape([b, t, j, d]);
        let x = x + self.skel_film.forward(h, cond.clone());

        // Cross: all T·7 tokens attend to the text tokens.
        let h = self.cross_norm.forward(x.clone()).reshape([b, t * j, d]);
        let mem = self.memory_norm.forward(memory);
        let h = self.cross_attn.forward(h, mem, masks.text.clone(), site(AttnKind::Cross), ctrl);
        let h = self.dropout.forward(h).reshape([b, t, j, d]);
        let x = x + self.cross_film.forward(h, cond.clone());

        // Feed-forward: MLP(GELU(MLP(LN(z)))).
        let h = self.ffn2.forward(gelu(self.ffn1.forward(self.ffn_norm.forward(x.clone()))));
        let h = self.dropout.forward(h);
        x + self.ffn_film.forward(h, cond)
    }
}
