//! The project's own evaluator, in the field's way (Guo et al. 2022; TMR,
//! Petrovich et al. 2023): a motion encoder and a text encoder mapped into one
//! unit-norm space by contrastive training, and a content-label classifier on
//! motion as a second view. HumanML3D's evaluator weights cannot be had here.
//!
//! Motion side: a frame-wise Linear, three temporal convolutions (strides 2, 2,
//! 1, like Guo et al.'s movement encoder) and masked mean + max pooling over
//! frames. Text side: an MLP over MiniLM's sentence embedding (the frozen
//! encoder the generator also reads: the model card says so).

use super::EvalError;
use burn::module::Module;
use burn::nn::conv::{Conv1d, Conv1dConfig};
use burn::nn::{Linear, LinearConfig, PaddingConfig1d};
use burn::tensor::activation::leaky_relu;
use burn::tensor::{Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvaluatorConfig {
    /// Motion features per frame (263 for HumanML3D's layout), z-normalised.
    pub feature_dim: usize,
    pub hidden: usize,
    /// The shared embedding space.
    pub embed: usize,
    /// Sentence embedding size of the text encoder (MiniLM: 384).
    pub text_dim: usize,
    /// The classifier's content labels, in logit order.
    pub labels: Vec<String>,
}

impl EvaluatorConfig {
    pub fn new(labels: Vec<String>) -> Self {
        EvaluatorConfig { feature_dim: 263, hidden: 128, embed: 128, text_dim: 384, labels }
    }

    pub fn init(&self, device: &Device) -> Result<Evaluator, EvalError> {
        if self.labels.len() < 2 || self.hidden == 0 || self.embed == 0 {
            return Err(EvalError::Config(format!(
                "an evaluator needs hidden, embed > 0 and at least 2 labels, got {self:?}"
            )));
        }
        Ok(Evaluator {
            motion: MotionEncoder::new(self, self.embed, device),
            text_in: LinearConfig::new(self.text_dim, self.hidden).init(device),
            text_out: LinearConfig::new(self.hidden, self.embed).init(device),
            classifier: MotionEncoder::new(self, self.labels.len(), device),
        })
    }
}

const SLOPE: f64 = 0.2;

#[derive(Module, Debug)]
pub struct MotionEncoder {
    input: Linear,
    convs: Vec<Conv1d>,
    pool: Linear,
    out: Linear,
}

/// Strides of the temporal convolutions.
const STRIDES: [usize; 3] = [2, 2, 1];

impl MotionEncoder {
    fn new(c: &EvaluatorConfig, out: usize, device: &Device) -> Self {
        let h = c.hidden;
        let convs = STRIDES
            .iter()
            .map(|&s| {
                let k = if s == 2 { 5 } else { 3 };
                Conv1dConfig::new(h, h, k)
                    .with_stride(s)
                    .with_padding(PaddingConfig1d::Explicit(k / 2, k / 2))
                    .init(device)
            })
            .collect();
        MotionEncoder {
            input: LinearConfig::new(c.feature_dim, h).init(device),
            convs,
            pool: LinearConfig::new(2 * h, h).init(device),
            out: LinearConfig::new(h, out).init(device),
        }
    }

    /// `x` [B, N, F] (zeros past each motion's length) → [B, out], not normalised.
    pub fn forward(&self, x: Tensor<3>, lengths: &[usize]) -> Tensor<2> {
        let device = x.device();
        let [b, n, _] = x.dims();
        let mut len: Vec<usize> = lengths.to_vec();
        let mut frames = n;
        // [B, H, N]: Conv1d's layout.
        let mut h = leaky_relu(self.input.forward(x), SLOPE).swap_dims(1, 2) * time_mask(&len, frames, &device);
        for (conv, &s) in self.convs.iter().zip(&STRIDES) {
            frames = frames.div_ceil(s);
            len.iter_mut().for_each(|l| *l = l.div_ceil(s));
            // Zeroing the padding after every layer makes a motion's code
            // independent of how far its batch was padded.
            h = leaky_relu(conv.forward(h), SLOPE) * time_mask(&len, frames, &device);
        }
        let m = time_mask(&len, frames, &device);
        let count = Tensor::<1>::from_data(
            TensorData::new(len.iter().map(|&l| l.max(1) as f32).collect::<Vec<_>>(), [b]),
            &device,
        );
        let mean = h.clone().sum_dim(2).squeeze_dims::<2>(&[2]) / count.unsqueeze_dim::<2>(1);
        let max = (h + (m - 1.0) * 1e4).max_dim(2).squeeze_dims::<2>(&[2]);
        let pooled = leaky_relu(self.pool.forward(Tensor::cat(vec![mean, max], 1)), SLOPE);
        self.out.forward(pooled)
    }
}

/// [B, 1, N]: 1 on each row's first `len` frames, 0 after.
fn time_mask(lengths: &[usize], n: usize, device: &Device) -> Tensor<3> {
    let v: Vec<f32> = lengths.iter().flat_map(|&l| (0..n).map(move |i| if i < l { 1.0 } else { 0.0 })).collect();
    Tensor::from_data(TensorData::new(v, [lengths.len(), 1, n]), device)
}

/// Rows scaled to unit length.
pub fn normalize(x: Tensor<2>) -> Tensor<2> {
    let norm = x.clone().powi_scalar(2).sum_dim(1).sqrt().clamp_min(1e-12);
    x / norm
}

#[derive(Module, Debug)]
pub struct Evaluator {
    pub motion: MotionEncoder,
    text_in: Linear,
    text_out: Linear,
    pub classifier: MotionEncoder,
}

impl Evaluator {
    /// Motion codes [B, E], unit norm.
    pub fn embed_motion(&self, x: Tensor<3>, lengths: &[usize]) -> Tensor<2> {
        normalize(self.motion.forward(x, lengths))
    }

    /// Text codes [B, E], unit norm, from sentence embeddings [B, text_dim].
    pub fn embed_text(&self, sentences: Tensor<2>) -> Tensor<2> {
        normalize(self.text_out.forward(leaky_relu(self.text_in.forward(sentences), SLOPE)))
    }

    /// Content-label logits [B, K].
    pub fn classify(&self, x: Tensor<3>, lengths: &[usize]) -> Tensor<2> {
        self.classifier.forward(x, lengths)
    }
}

const KIND: crate::store::Kind = crate::store::Kind {
    name: "evaluator",
    title: "evaluator",
    version: 2,
    legacy_magic: b"SALADEVL",
    legacy_version: 1,
};

/// Evaluator weights files (the layout of [`crate::store`]).
impl Evaluator {
    pub fn to_bytes(&self, config: &EvaluatorConfig) -> Result<Vec<u8>, EvalError> {
        Ok(crate::store::save(self, &KIND, config, burn::tensor::DType::F32)?)
    }

    pub fn load_bytes(bytes: &[u8], device: &Device) -> Result<(Self, EvaluatorConfig), EvalError> {
        let (config, record): (EvaluatorConfig, _) = crate::store::open(&KIND, bytes)?;
        let mut model = config.init(device)?;
        crate::store::params_from_bytes(&mut model, record, KIND.title)?;
        Ok((model, config))
    }
}

/// Normalised feature rows (frames × F each) as a zero-padded batch [B, N, F].
pub fn motion_batch(motions: &[&[f32]], dim: usize, device: &Device) -> (Tensor<3>, Vec<usize>) {
    let lengths: Vec<usize> = motions.iter().map(|m| m.len() / dim).collect();
    let n = lengths.iter().copied().max().unwrap_or(0).max(1);
    let mut v = vec![0f32; motions.len() * n * dim];
    for (i, m) in motions.iter().enumerate() {
        v[i * n * dim..i * n * dim + m.len()].copy_from_slice(m);
    }
    (Tensor::from_data(TensorData::new(v, [motions.len(), n, dim]), device), lengths)
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Distribution;

    fn rows(t: Tensor<2>) -> Vec<f32> {
        t.into_data().try_into_vec_as::<f32>().unwrap()
    }

    #[test]
    fn a_code_does_not_depend_on_its_batch_padding() {
        let d = Device::flex();
        d.seed(3);
        let e =
            EvaluatorConfig { feature_dim: 6, hidden: 8, embed: 4, text_dim: 5, labels: vec!["a".into(), "b".into()] }
                .init(&d)
                .unwrap();
        let long: Vec<f32> =
            Tensor::<2>::random([50, 6], Distribution::Normal(0.0, 1.0), &d).into_data().try_into_vec_as().unwrap();
        let short = &long[..21 * 6];
        let (x, l) = motion_batch(&[short], 6, &d);
        let alone = rows(e.embed_motion(x, &l));
        let (x, l) = motion_batch(&[&long, short], 6, &d);
        let batched = rows(e.embed_motion(x, &l));
        let diff = alone.iter().zip(&batched[4..]).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
        assert!(diff < 1e-5, "padding changed the code by {diff}");
        let norm: f32 = batched[..4].iter().map(|v| v * v).sum();
        assert!((norm - 1.0).abs() < 1e-5);
        assert_eq!(e.classify(motion_batch(&[short], 6, &d).0, &[21]).dims(), [1, 2]);
        assert!(EvaluatorConfig { labels: vec![], ..EvaluatorConfig::new(vec![]) }.init(&d).is_err());
        // Weights files round-trip; another kind of file is refused.
        let cfg =
            EvaluatorConfig { feature_dim: 6, hidden: 8, embed: 4, text_dim: 5, labels: vec!["a".into(), "b".into()] };
        let (back, c2) = Evaluator::load_bytes(&e.to_bytes(&cfg).unwrap(), &d).unwrap();
        assert_eq!(c2, cfg);
        let (x, l) = motion_batch(&[short], 6, &d);
        assert_eq!(rows(back.embed_motion(x, &l)), alone);
        assert!(Evaluator::load_bytes(b"SALADVAE\x02\0\0\0\0\0\0\0", &d)
            .unwrap_err()
            .to_string()
            .contains("not evaluator weights"));
        let mut bad = e.to_bytes(&cfg).unwrap();
        bad.truncate(bad.len() / 2);
        assert!(Evaluator::load_bytes(&bad, &d).is_err());
    }
}
