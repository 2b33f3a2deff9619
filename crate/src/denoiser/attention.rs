//! Multi-head attention written once, with a hook through which an
//! attention controller (the editing logic, kept outside) reads and replaces
//! the attention maps — Prompt-to-Prompt's design.

use crate::nn::attention_softmax;
use burn::module::Module;
use burn::nn::{Dropout, DropoutConfig, Linear, LinearConfig};
use burn::tensor::{Device, Tensor};

/// Which attention of the skeleto-temporal layer a map comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum AttnKind {
    /// Per body part over frames: maps `[B·7, H, T, T]`.
    Temporal,
    /// Per frame over body parts: maps `[B·T, H, 7, 7]`.
    Skeletal,
    /// Every latent token to the text tokens: maps `[B, H, T·7, L]`.
    Cross,
}

/// Where in the network an attention map is computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct AttnSite {
    pub kind: AttnKind,
    pub layer: usize,
}

/// Which rows of a guidance batch `[uncond × B, cond × B]` a controller
/// reads or changes: where they are not both halves at once, the halves may
/// run apart (on two CPU cores, `Denoiser::forward`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Watched {
    Nothing,
    /// The conditional half only, which it may then see alone as a batch of B.
    CondHalf,
    /// Rows of both halves together (editing's lockstep batch).
    All,
}

/// Sees every attention map (after softmax) and returns the one to use.
pub trait AttentionController: Send {
    fn attention(&mut self, site: AttnSite, weights: Tensor<4>) -> Tensor<4>;

    fn watched(&self) -> Watched {
        Watched::All
    }
}

/// The plain network: maps pass through unchanged.
pub struct NoControl;

impl AttentionController for NoControl {
    fn attention(&mut self, _site: AttnSite, weights: Tensor<4>) -> Tensor<4> {
        weights
    }

    fn watched(&self) -> Watched {
        Watched::Nothing
    }
}

/// `C` with every row watched, so the forward keeps its batch whole (the
/// path of the wasm build; benchmarks and tests compare against it).
pub struct OneBatch<C>(pub C);

impl<C: AttentionController> AttentionController for OneBatch<C> {
    fn attention(&mut self, site: AttnSite, weights: Tensor<4>) -> Tensor<4> {
        self.0.attention(site, weights)
    }
}

/// Additive mask value for padded keys: exp underflows to exactly 0 in f32.
pub const MASKED: f32 = -1e9;

#[derive(Module, Debug)]
pub struct MultiHeadAttention {
    pub wq: Linear,
    pub wk: Linear,
    pub wv: Linear,
    pub wo: Linear,
    pub dropout: Dropout,
    pub heads: usize,
}

#[derive(Debug, Clone)]
pub struct MultiHeadAttentionConfig {
    pub dim: usize,
    pub heads: usize,
    pub dropout: f64,
}

impl MultiHeadAttentionConfig {
    pub fn init(&self, device: &Device) -> MultiHeadAttention {
        let lin = || LinearConfig::new(self.dim, self.dim).init(device);
        MultiHeadAttention {
            wq: lin(),
            wk: lin(),
            wv: lin(),
            wo: lin(),
            dropout: DropoutConfig::new(self.dropout).init(),
            heads: self.heads,
        }
    }
}

impl MultiHeadAttention {
    /// softmax(Q Kᵀ / √d + mask) V, with the map passed through `ctrl`.
    /// `query` [N, Lq, D], `memory` [N, Lk, D], `mask` additive [N, 1, 1, Lk].
    pub fn forward(
        &self,
        query: Tensor<3>,
        memory: Tensor<3>,
        mask: Option<Tensor<4>>,
        site: AttnSite,
        ctrl: &mut dyn AttentionController,
    ) -> Tensor<3> {
        let [n, lq, d] = query.dims();
        let lk = memory.dims()[1];
        let (h, hd) = (self.heads, d / self.heads);
        let heads = |x: Tensor<3>, l: usize| x.reshape([n, l, h, hd]).swap_dims(1, 2);
        let q = heads(self.wq.forward(query), lq);
        let k = heads(self.wk.forward(memory.clone()), lk);
        let v = heads(self.wv.forward(memory), lk);
        let scores = q.matmul(k.swap_dims(2, 3));
        let weights = attention_softmax(scores, (hd as f64).sqrt(), mask);
        let weights = ctrl.attention(site, self.dropout.forward(weights));
        let out = weights.matmul(v).swap_dims(1, 2).reshape([n, lq, d]);
        self.wo.forward(out)
    }
}
