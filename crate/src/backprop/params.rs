//! A burn module's parameters as flat buffers with gradient buffers beside
//! them, and the gradients handed back to burn's optimiser by parameter id.

use super::ops;
use burn::module::ParamId;
use burn::nn::{LayerNorm, Linear};
use burn::optim::GradientsParams;
use burn::tensor::{Device, Tensor, TensorData};

pub(super) fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().convert::<f32>().try_into_vec::<f32>().expect("f32 parameters")
}

/// A `Linear` (weight [i, o], as burn stores it).
pub struct Lin {
    pub w: Vec<f32>,
    pub b: Vec<f32>,
    pub i: usize,
    pub o: usize,
    pub gw: Vec<f32>,
    pub gb: Vec<f32>,
    ids: (ParamId, Option<ParamId>),
}

impl Lin {
    pub fn of(l: &Linear) -> Self {
        let [i, o] = l.weight.val().dims();
        let b = l.bias.as_ref().map_or(vec![0.0; o], |b| values(b.val()));
        Lin {
            w: values(l.weight.val()),
            b,
            i,
            o,
            gw: vec![0.0; i * o],
            gb: vec![0.0; o],
            ids: (l.weight.id, l.bias.as_ref().map(|b| b.id)),
        }
    }

    pub fn forward(&self, x: &[f32]) -> Vec<f32> {
        ops::linear(x, &self.w, &self.b, x.len() / self.i, self.i, self.o)
    }

    /// Accumulates the parameter gradients; returns dx when asked.
    pub fn backward(&mut self, dy: &[f32], x: &[f32], want_dx: bool) -> Option<Vec<f32>> {
        ops::linear_backward(dy, x, &self.w, x.len() / self.i, self.i, self.o, &mut self.gw, &mut self.gb, want_dx)
    }

    pub fn register(self, grads: &mut GradientsParams, device: &Device) {
        grads.register(self.ids.0, Tensor::<2>::from_data(TensorData::new(self.gw, [self.i, self.o]), device));
        if let Some(id) = self.ids.1 {
            grads.register(id, Tensor::<1>::from_data(TensorData::new(self.gb, [self.o]), device));
        }
    }
}

/// A `LayerNorm` (ε = 1e-5, burn's default, which every norm here uses).
pub struct Norm {
    pub g: Vec<f32>,
    pub b: Vec<f32>,
    pub gg: Vec<f32>,
    pub gb: Vec<f32>,
    ids: (ParamId, Option<ParamId>),
}

/// What the LayerNorm backward needs: x̂ and 1/σ per row.
pub struct NormTape {
    xhat: Vec<f32>,
    rstd: Vec<f32>,
}

impl Norm {
    pub fn of(n: &LayerNorm) -> Self {
        let g = values(n.gamma.val());
        let d = g.len();
        Norm {
            b: n.beta.as_ref().map_or(vec![0.0; d], |b| values(b.val())),
            g,
            gg: vec![0.0; d],
            gb: vec![0.0; d],
            ids: (n.gamma.id, n.beta.as_ref().map(|b| b.id)),
        }
    }

    pub fn forward(&self, x: &[f32]) -> (Vec<f32>, NormTape) {
        let (y, xhat, rstd) = ops::layer_norm(x, &self.g, &self.b, self.g.len());
        (y, NormTape { xhat, rstd })
    }

    /// Adds the input gradient into `dx`.
    pub fn backward(&mut self, dy: &[f32], tape: &NormTape, dx: &mut [f32]) {
        ops::layer_norm_backward(dy, &tape.xhat, &tape.rstd, &self.g, self.g.len(), dx, &mut self.gg, &mut self.gb);
    }

    pub fn register(self, grads: &mut GradientsParams, device: &Device) {
        let d = self.g.len();
        grads.register(self.ids.0, Tensor::<1>::from_data(TensorData::new(self.gg, [d]), device));
        if let Some(id) = self.ids.1 {
            grads.register(id, Tensor::<1>::from_data(TensorData::new(self.gb, [d]), device));
        }
    }
}
