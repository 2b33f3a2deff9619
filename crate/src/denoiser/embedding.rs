//! Timestep and positional embeddings.

use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::tensor::activation::silu;
use burn::tensor::{Device, Tensor, TensorData};

/// Sinusoidal features of the timestep ([cos | sin], max period 10⁴), then
/// Linear, SiLU, Linear (GLIDE/DiT's timestep embedder).
#[derive(Module, Debug)]
pub struct TimestepEmbedding {
    pub linear1: Linear,
    pub linear2: Linear,
    pub frequencies: usize,
}

impl TimestepEmbedding {
    pub fn new(dim: usize, device: &Device) -> Self {
        let frequencies = 256;
        TimestepEmbedding {
            linear1: LinearConfig::new(frequencies, dim).init(device),
            linear2: LinearConfig::new(dim, dim).init(device),
            frequencies,
        }
    }

    pub fn sinusoid(t: &[usize], dim: usize) -> Vec<f32> {
        let half = dim / 2;
        let mut out = Vec::with_capacity(t.len() * dim);
        for &t in t {
            let args: Vec<f64> =
                (0..half).map(|i| t as f64 * (-(10000f64.ln()) * i as f64 / half as f64).exp()).collect();
            out.extend(args.iter().map(|a| a.cos() as f32));
            out.extend(args.iter().map(|a| a.sin() as f32));
            if dim % 2 == 1 {
                out.push(0.0);
            }
        }
        out
    }

    /// [B] timesteps to [B, D].
    pub fn forward(&self, t: &[usize], device: &Device) -> Tensor<2> {
        let f = Tensor::from_data(
            TensorData::new(Self::sinusoid(t, self.frequencies), [t.len(), self.frequencies]),
            device,
        );
        self.linear2.forward(silu(self.linear1.forward(f)))
    }
}

/// Transformer sinusoidal positions (sin on even channels, cos on odd) for
/// `len` positions: SALAD numbers the latent tokens t·7 + j.
pub fn positional_encoding(len: usize, dim: usize, device: &Device) -> Tensor<2> {
    let mut pe = vec![0f32; len * dim];
    for pos in 0..len {
        for i in (0..dim).step_by(2) {
            let div = (i as f64 * -(10000f64.ln()) / dim as f64).exp();
            pe[pos * dim + i] = (pos as f64 * div).sin() as f32;
            if i + 1 < dim {
                pe[pos * dim + i + 1] = (pos as f64 * div).cos() as f32;
            }
        }
    }
    Tensor::from_data(TensorData::new(pe, [len, dim]), device)
}
