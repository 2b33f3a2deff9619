//! BERT encoder (Devlin et al. 2019) as all-MiniLM-L6-v2 uses it: absolute
//! position embeddings, post-norm layers, exact (erf) GELU. Backend-agnostic: the
//! device picks the backend at run time, so this one definition runs natively and
//! in the browser.
//!
//! Parameter paths (what [`super::weights`] maps the Hugging Face names onto):
//! `embeddings.{word_embeddings, position_embeddings, token_type_embeddings, layer_norm}`,
//! `layers.N.attention.{query, key, value, output, norm}`, `layers.N.{intermediate, output, norm}`.

use crate::nn::gelu;
use burn::config::Config;
use burn::module::Module;
use burn::nn::{Embedding, EmbeddingConfig, LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::tensor::activation::softmax;
use burn::tensor::{Bool, Device, Int, Tensor, TensorData};

/// Shape of the encoder; the defaults are all-MiniLM-L6-v2's.
#[derive(Config, Debug, PartialEq)]
pub struct BertConfig {
    #[config(default = 30522)]
    pub vocab_size: usize,
    #[config(default = 384)]
    pub hidden_size: usize,
    #[config(default = 6)]
    pub num_layers: usize,
    #[config(default = 12)]
    pub num_heads: usize,
    #[config(default = 1536)]
    pub intermediate_size: usize,
    #[config(default = 512)]
    pub max_position_embeddings: usize,
    #[config(default = 2)]
    pub type_vocab_size: usize,
    #[config(default = 1e-12)]
    pub layer_norm_eps: f64,
}

impl BertConfig {
    /// all-MiniLM-L6-v2: 6 layers, hidden 384, 12 heads, FFN 1536, vocab 30,522.
    pub fn minilm_l6() -> Self {
        Self::new()
    }

    /// A randomly initialised encoder (weights are loaded into it afterwards).
    pub fn init(&self, device: &Device) -> Bert {
        assert!(self.hidden_size.is_multiple_of(self.num_heads), "hidden size must split evenly into heads");
        let norm = || LayerNormConfig::new(self.hidden_size).with_epsilon(self.layer_norm_eps).init(device);
        let linear = |i, o| LinearConfig::new(i, o).init(device);
        let embeddings = BertEmbeddings {
            word_embeddings: EmbeddingConfig::new(self.vocab_size, self.hidden_size).init(device),
            position_embeddings: EmbeddingConfig::new(self.max_position_embeddings, self.hidden_size).init(device),
            token_type_embeddings: EmbeddingConfig::new(self.type_vocab_size, self.hidden_size).init(device),
            layer_norm: norm(),
        };
        let h = self.hidden_size;
        let layers = (0..self.num_layers)
            .map(|_| BertLayer {
                attention: SelfAttention {
                    query: linear(h, h),
                    key: linear(h, h),
                    value: linear(h, h),
                    output: linear(h, h),
                    norm: norm(),
                    num_heads: self.num_heads,
                },
                intermediate: linear(h, self.intermediate_size),
                output: linear(self.intermediate_size, h),
                norm: norm(),
            })
            .collect();
        Bert { embeddings, layers }
    }
}

/// Token + position + segment embeddings, then LayerNorm.
#[derive(Module, Debug)]
pub struct BertEmbeddings {
    pub word_embeddings: Embedding,
    pub position_embeddings: Embedding,
    pub token_type_embeddings: Embedding,
    pub layer_norm: LayerNorm,
}

impl BertEmbeddings {
    /// `ids [B, L] -> [B, L, H]`. Every token has segment 0 (single sentences).
    pub fn forward(&self, ids: Tensor<2, Int>) -> Tensor<3> {
        let [_, l] = ids.dims();
        let device = ids.device();
        let positions = Tensor::<1, Int>::arange(0..l as i64, &device).reshape([1, l]);
        let segments = Tensor::<2, Int>::zeros([1, l], &device);
        let x = self.word_embeddings.forward(ids)
            + self.position_embeddings.forward(positions)
            + self.token_type_embeddings.forward(segments);
        self.layer_norm.forward(x)
    }
}

/// Multi-head self-attention with its output projection and post-norm residual
/// (Hugging Face's `BertAttention` = `BertSelfAttention` + `BertSelfOutput`).
#[derive(Module, Debug)]
pub struct SelfAttention {
    pub query: Linear,
    pub key: Linear,
    pub value: Linear,
    pub output: Linear,
    pub norm: LayerNorm,
    #[module(skip)]
    pub num_heads: usize,
}

impl SelfAttention {
    /// `x [B, L, H]`, `bias [B, 1, 1, L]` (0 for tokens, a large negative number for padding).
    pub fn forward(&self, x: Tensor<3>, bias: Tensor<4>) -> Tensor<3> {
        let [b, l, h] = x.dims();
        let d = h / self.num_heads;
        let heads = |t: Tensor<3>| t.reshape([b, l, self.num_heads, d]).swap_dims(1, 2); // [B, nh, L, d]
        let q = heads(self.query.forward(x.clone()));
        let k = heads(self.key.forward(x.clone()));
        let v = heads(self.value.forward(x.clone()));
        // softmax(Q Kᵀ / √d + mask) V
        let scores = q.matmul(k.swap_dims(2, 3)) / (d as f64).sqrt() + bias;
        let context = softmax(scores, 3).matmul(v).swap_dims(1, 2).reshape([b, l, h]);
        self.norm.forward(x + self.output.forward(context))
    }
}

/// One encoder layer: attention, then the GELU feed-forward, each with a
/// residual followed by LayerNorm (post-norm).
#[derive(Module, Debug)]
pub struct BertLayer {
    pub attention: SelfAttention,
    pub intermediate: Linear,
    pub output: Linear,
    pub norm: LayerNorm,
}

impl BertLayer {
    pub fn forward(&self, x: Tensor<3>, bias: Tensor<4>) -> Tensor<3> {
        let x = self.attention.forward(x, bias);
        let h = gelu(self.intermediate.forward(x.clone()));
        self.norm.forward(x + self.output.forward(h))
    }
}

/// The encoder: embeddings and a stack of layers; no pooler (SALAD uses the
/// per-token states, the sentence embedding is a mean over them).
#[derive(Module, Debug)]
pub struct Bert {
    pub embeddings: BertEmbeddings,
    pub layers: Vec<BertLayer>,
}

impl Bert {
    /// Last hidden state `[B, L, H]` of token ids `[B, L]` with `mask [B, L]`
    /// (true for tokens, false for padding: no token attends to padding).
    pub fn forward(&self, ids: Tensor<2, Int>, mask: Tensor<2, Bool>) -> Tensor<3> {
        let [b, l] = ids.dims();
        // -1e4 rather than -inf: a padded row stays finite, and it fits in f16.
        let bias = (mask.float() - 1.0).mul_scalar(1e4).reshape([b, 1, 1, l]);
        let mut x = self.embeddings.forward(ids);
        for layer in &self.layers {
            x = layer.forward(x, bias.clone());
        }
        x
    }

    /// Hidden size H.
    pub fn hidden_size(&self) -> usize {
        self.embeddings.word_embeddings.weight.dims()[1]
    }

    /// Vocabulary size.
    pub fn vocab_size(&self) -> usize {
        self.embeddings.word_embeddings.weight.dims()[0]
    }

    /// Longest sequence the position embeddings cover.
    pub fn max_positions(&self) -> usize {
        self.embeddings.position_embeddings.weight.dims()[0]
    }
}

/// Sentence embedding of sentence-transformers' all-MiniLM-L6-v2: the mean of the
/// token states over the mask (`[CLS]`, `[SEP]` included), L2-normalised. `[B, H]`.
pub fn mean_pool_normalized(hidden: Tensor<3>, mask: Tensor<2, Bool>) -> Tensor<2> {
    let [b, _, h] = hidden.dims();
    let m = mask.float().unsqueeze_dim::<3>(2); // [B, L, 1]
    let count = m.clone().sum_dim(1).reshape([b, 1]).clamp_min(1e-9);
    let mean = (hidden * m).sum_dim(1).reshape([b, h]) / count;
    let norm = mean.clone().powi_scalar(2).sum_dim(1).sqrt().clamp_min(1e-12);
    mean / norm
}

/// Ids and mask tensors `[B, L]` of token-id rows, right-padded with `pad_id`.
pub fn pad_batch(rows: &[&[u32]], pad_id: u32, device: &Device) -> (Tensor<2, Int>, Tensor<2, Bool>) {
    let b = rows.len();
    let l = rows.iter().map(|r| r.len()).max().unwrap_or(0);
    let mut ids = vec![pad_id as i64; b * l];
    let mut mask = vec![false; b * l];
    for (i, r) in rows.iter().enumerate() {
        for (j, &id) in r.iter().enumerate() {
            ids[i * l + j] = id as i64;
            mask[i * l + j] = true;
        }
    }
    (Tensor::from_data(TensorData::new(ids, [b, l]), device), Tensor::from_data(TensorData::new(mask, [b, l]), device))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tiny() -> BertConfig {
        BertConfig::new()
            .with_vocab_size(50)
            .with_hidden_size(16)
            .with_num_layers(2)
            .with_num_heads(4)
            .with_intermediate_size(32)
            .with_max_position_embeddings(20)
    }

    fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
        t.into_data().try_into_vec_as::<f32>().unwrap()
    }

    #[test]
    fn shapes_and_padding_do_not_leak() {
        let dev = Device::flex();
        let bert = tiny().init(&dev);
        let (ids, mask) = pad_batch(&[&[1, 5, 7, 2], &[1, 9, 2]], 0, &dev);
        let h = bert.forward(ids, mask);
        assert_eq!(h.dims(), [2, 4, 16]);
        // The short row alone gives the same states as inside the padded batch.
        let (ids1, mask1) = pad_batch(&[&[1, 9, 2]], 0, &dev);
        let alone = to_vec(bert.forward(ids1, mask1));
        let batched = to_vec(h.slice([1..2, 0..3]));
        for (a, b) in alone.iter().zip(&batched) {
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        }
    }

    #[test]
    fn sentence_embedding_has_unit_norm_and_ignores_padding() {
        let dev = Device::flex();
        let hidden =
            Tensor::<3>::from_data(TensorData::new(vec![3.0f32, 0.0, 1.0, 0.0, 100.0, 100.0], [1, 3, 2]), &dev);
        let mask = Tensor::<2, Bool>::from_data(TensorData::new(vec![true, true, false], [1, 3]), &dev);
        let e = to_vec(mean_pool_normalized(hidden, mask));
        assert!((e[0] - 1.0).abs() < 1e-6 && e[1].abs() < 1e-6, "{e:?}");
    }

    #[test]
    fn config_defaults_are_minilm() {
        let c = BertConfig::minilm_l6();
        assert_eq!(
            (c.vocab_size, c.hidden_size, c.num_layers, c.num_heads, c.intermediate_size),
            (30522, 384, 6, 12, 1536)
        );
        assert_eq!(c.layer_norm_eps, 1e-12);
    }
}
