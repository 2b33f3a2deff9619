//! Joint-wise input and output MLPs (`MotionEncoder` / `MotionDecoder` of
//! `models/vae/encdec.py`) and the per-body-part latent head (`MultiLinear`
//! of `models/skeleton/linear.py`).

use crate::nn::gelu;
use burn::module::{Module, Param};
use burn::nn::{Linear, LinearConfig};
use burn::tensor::{Device, Distribution, Int, Tensor, TensorData};

use crate::motion::joint_split::joint_indices;
use crate::skeleton::Skeleton;

/// `Linear(a -> b), GELU, Linear(b -> c)`.
#[derive(Module, Debug)]
pub struct Mlp {
    pub fc1: Linear,
    pub fc2: Linear,
}

impl Mlp {
    pub fn new(d_in: usize, d_hidden: usize, d_out: usize, device: &Device) -> Self {
        Mlp {
            fc1: LinearConfig::new(d_in, d_hidden).init(device),
            fc2: LinearConfig::new(d_hidden, d_out).init(device),
        }
    }

    pub fn forward<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        self.fc2.forward(gelu(self.fc1.forward(x)))
    }
}

/// The feature permutation that lists joint 0's channels, then joint 1's, ...
fn permutation(skel: &Skeleton) -> (Vec<i64>, Vec<usize>) {
    let idx = joint_indices(skel);
    let dims = idx.iter().map(Vec::len).collect();
    (idx.concat().into_iter().map(|i| i as i64).collect(), dims)
}

/// Joint-wise input: gathers each joint's 7, 12 or 13 channels of the 263
/// features and lifts them with the joint's own MLP to C channels.
#[derive(Module, Debug)]
pub struct JointEncoder {
    pub mlps: Vec<Mlp>,
    /// Feature indices, joint by joint (a constant).
    pub gather: Tensor<1, Int>,
    #[module(skip)]
    pub dims: Vec<usize>,
}

impl JointEncoder {
    pub fn new(skel: &Skeleton, channels: usize, device: &Device) -> Self {
        let (perm, dims) = permutation(skel);
        let n = perm.len();
        let mlps = dims.iter().map(|&d| Mlp::new(d, channels, channels, device)).collect();
        JointEncoder { mlps, gather: Tensor::from_data(TensorData::new(perm, [n]), device), dims }
    }

    /// `[B, N, 263] -> [B, N, J, C]`.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<4> {
        let x = x.select(2, self.gather.clone());
        let mut start = 0;
        let mut joints = Vec::with_capacity(self.mlps.len());
        for (mlp, &d) in self.mlps.iter().zip(&self.dims) {
            joints.push(mlp.forward(x.clone().narrow(2, start, d)));
            start += d;
        }
        Tensor::stack(joints, 2)
    }
}

/// Joint-wise output: every joint's MLP maps C channels back to its own
/// features, which are scattered to their places in the 263-vector.
#[derive(Module, Debug)]
pub struct JointDecoder {
    pub mlps: Vec<Mlp>,
    /// Inverse of the encoder's permutation (a constant).
    pub scatter: Tensor<1, Int>,
}

impl JointDecoder {
    pub fn new(skel: &Skeleton, channels: usize, device: &Device) -> Self {
        let (perm, dims) = permutation(skel);
        let mut inverse = vec![0i64; perm.len()];
        for (pos, &feature) in perm.iter().enumerate() {
            inverse[feature as usize] = pos as i64;
        }
        let n = inverse.len();
        let mlps = dims.iter().map(|&d| Mlp::new(channels, channels, d, device)).collect();
        JointDecoder { mlps, scatter: Tensor::from_data(TensorData::new(inverse, [n]), device) }
    }

    /// `[B, N, J, C] -> [B, N, 263]`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<3> {
        let parts = self
            .mlps
            .iter()
            .enumerate()
            .map(|(j, mlp)| mlp.forward(x.clone().narrow(2, j, 1).squeeze_dim::<3>(2)))
            .collect();
        Tensor::cat(parts, 2).select(2, self.scatter.clone())
    }
}

/// One `Linear(C -> 2·latent)` per body part, stored as the official
/// `MultiLinear`: weight `[P, C, 2·latent]`, bias `[P, 2·latent]`.
#[derive(Module, Debug)]
pub struct PartLinear {
    pub weight: Param<Tensor<3>>,
    pub bias: Param<Tensor<2>>,
}

impl PartLinear {
    /// Initialised like `MultiLinear.reset_parameters`: torch's Kaiming
    /// uniform (a = √5) on the 3-D weight takes fan-in = C · out, and the
    /// bias bound uses fan-in = out (the second dim of `weight[0]`).
    pub fn new(parts: usize, d_in: usize, d_out: usize, device: &Device) -> Self {
        let wb = 1.0 / ((d_in * d_out) as f64).sqrt();
        let bb = 1.0 / (d_out as f64).sqrt();
        PartLinear {
            weight: Param::from_tensor(Tensor::random([parts, d_in, d_out], Distribution::Uniform(-wb, wb), device)),
            bias: Param::from_tensor(Tensor::random([parts, d_out], Distribution::Uniform(-bb, bb), device)),
        }
    }

    /// `[B, T, P, C] -> [B, T, P, out]`, part p through its own weights.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let [b, t, p, c] = x.dims();
        // Parts become the matmul batch: [P, B·T, C] @ [P, C, out].
        let x = x.permute([2, 0, 1, 3]).reshape([p, b * t, c]);
        let y = x.matmul(self.weight.val());
        let out = y.dims()[2];
        let y = y.reshape([p, b, t, out]).permute([1, 2, 0, 3]);
        y + self.bias.val().unsqueeze::<4>()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::skeleton::HUMANML3D;
    use crate::vae::tests::{assert_close, device, to_vec};

    #[test]
    fn encoder_reads_each_joints_own_features() {
        let dev = device();
        let mut enc = JointEncoder::new(&HUMANML3D, 4, &dev);
        // Make joint 7's MLP a probe: fc1 sums its inputs weighted by position, GELU, fc2 identity.
        let d = enc.dims[7];
        let w: Vec<f32> = (0..d).flat_map(|i| [(i + 1) as f32 * 1e-3, 0.0, 0.0, 0.0]).collect();
        enc.mlps[7].fc1.weight = Param::from_data(TensorData::new(w, [d, 4]), &dev);
        enc.mlps[7].fc1.bias = Some(Param::from_data(TensorData::new(vec![10.0f32; 4], [4]), &dev));
        let eye: Vec<f32> = (0..16).map(|i| if i % 5 == 0 { 1.0 } else { 0.0 }).collect();
        enc.mlps[7].fc2.weight = Param::from_data(TensorData::new(eye, [4, 4]), &dev);
        enc.mlps[7].fc2.bias = Some(Param::from_data(TensorData::new(vec![0.0f32; 4], [4]), &dev));
        let row: Vec<f32> = (0..263).map(|i| i as f32).collect();
        let y = to_vec(enc.forward(Tensor::from_data(TensorData::new(row, [1, 1, 263]), &dev)));
        let idx = &joint_indices(&HUMANML3D)[7];
        let want = 10.0 + idx.iter().enumerate().map(|(i, &f)| (i + 1) as f32 * 1e-3 * f as f32).sum::<f32>();
        // GELU(x) = x for x this large.
        assert_close(&y[7 * 4..7 * 4 + 1], &[want], 1e-4);
    }

    #[test]
    fn decoder_scatters_back_to_the_feature_layout() {
        let dev = device();
        let mut dec = JointDecoder::new(&HUMANML3D, 2, &dev);
        // Every joint's fc2 outputs only its bias: feature slot k of joint j holds 1000 j + k.
        for (j, mlp) in dec.mlps.iter_mut().enumerate() {
            let d = mlp.fc2.weight.dims()[1];
            mlp.fc2.weight = Param::from_data(TensorData::new(vec![0.0f32; 2 * d], [2, d]), &dev);
            let b: Vec<f32> = (0..d).map(|k| (1000 * j + k) as f32).collect();
            mlp.fc2.bias = Some(Param::from_data(TensorData::new(b, [d]), &dev));
        }
        let y = to_vec(dec.forward(Tensor::zeros([1, 1, 22, 2], &dev)));
        for (j, idx) in joint_indices(&HUMANML3D).iter().enumerate() {
            for (k, &f) in idx.iter().enumerate() {
                assert_eq!(y[f], (1000 * j + k) as f32, "feature {f}");
            }
        }
    }

    #[test]
    fn part_linear_uses_each_parts_weights() {
        let dev = device();
        let mut head = PartLinear::new(2, 2, 1, &dev);
        head.weight = Param::from_data(TensorData::new(vec![1.0f32, 2.0, 3.0, 4.0], [2, 2, 1]), &dev);
        head.bias = Param::from_data(TensorData::new(vec![0.5f32, -0.5], [2, 1]), &dev);
        let x = Tensor::<4>::from_data(TensorData::new(vec![1.0f32, 1.0, 1.0, 2.0], [1, 1, 2, 2]), &dev);
        // Part 0: 1 + 2 + 0.5; part 1: 3 + 8 - 0.5.
        assert_close(&to_vec(head.forward(x)), &[3.5, 10.5], 1e-6);
    }
}
