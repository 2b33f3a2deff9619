//! Skeleto-temporal convolution (`models/skeleton/conv.py`).
//!
//! Every tensor here is `[B, T, J, C]`: batch, frames, joints, channels.

use burn::module::Module;
use burn::nn::conv::{Conv1d, Conv1dConfig};
use burn::nn::{Dropout, DropoutConfig, Linear, LinearConfig, PaddingConfig1d};
use burn::tensor::activation;
use burn::tensor::module::linear;
use burn::tensor::{Device, Tensor, TensorData};

use crate::nn::gelu;
use crate::skeleton::PoolLevel;

/// SkelConv: `h'_j = Θ1 h_j + mean_{n ∈ N(j)} Θ2 h_n`, N(j) including j
/// (the official `GraphConv`).
#[derive(Module, Debug)]
pub struct SkelConv {
    pub theta1: Linear,
    pub theta2: Linear,
    /// Row-normalised adjacency with self loops, `[J, J]` (a constant).
    pub adjacency: Tensor<2>,
}

#[derive(Debug, Clone)]
pub struct SkelConvConfig {
    pub channels: usize,
}

impl SkelConvConfig {
    pub fn init(&self, level: &PoolLevel, device: &Device) -> SkelConv {
        let j = level.len();
        let adjacency = Tensor::from_data(TensorData::new(level.mean_adjacency(), [j, j]), device);
        SkelConv {
            theta1: LinearConfig::new(self.channels, self.channels).init(device),
            theta2: LinearConfig::new(self.channels, self.channels).init(device),
            adjacency,
        }
    }
}

impl SkelConv {
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let own = self.theta1.forward(x.clone());
        // [1, 1, J, J] @ [B, T, J, C]: the mean over every joint's neighbourhood.
        let neighbours = self.adjacency.clone().unsqueeze::<4>().matmul(self.theta2.forward(x));
        own + neighbours
    }
}

/// TempConv: a 1-D convolution over time, one set of weights for all joints.
#[derive(Module, Debug)]
pub struct TempConv {
    pub conv: Conv1d,
}

#[derive(Debug, Clone)]
pub struct TempConvConfig {
    pub channels: usize,
    pub kernel_size: usize,
}

impl TempConvConfig {
    pub fn init(&self, device: &Device) -> TempConv {
        let conv = Conv1dConfig::new(self.channels, self.channels, self.kernel_size)
            .with_padding(PaddingConfig1d::Explicit((self.kernel_size - 1) / 2, (self.kernel_size - 1) / 2))
            .init(device);
        TempConv { conv }
    }
}

impl TempConv {
    /// Tap k of the kernel as a `[C_in, C_out]` matrix: what frame `t + k - K/2` contributes.
    pub fn tap(&self, k: usize) -> Tensor<2> {
        let [c_out, c_in, _] = self.conv.weight.dims();
        self.conv.weight.val().narrow(2, k, 1).reshape([c_out, c_in]).transpose()
    }

    /// `Σ_k shift(x · W_k, k - K/2)` over the taps, skipping tap `skip`.
    /// Shifting reads frame `t + k - K/2` with zeros outside the clip: the
    /// cross-correlation with zero padding that `Conv1d` computes.
    fn taps(&self, x: Tensor<4>, skip: Option<usize>) -> Option<Tensor<4>> {
        let k_size = self.conv.kernel_size;
        let pad = (k_size - 1) / 2;
        (0..k_size)
            .filter(|&k| Some(k) != skip)
            .map(|k| shift_time(linear(x.clone(), self.tap(k), None), k as isize - pad as isize))
            .reduce(|a, b| a + b)
    }

    /// The same as `Conv1d` over `[B·J, C, T]`, computed in the `[B, T, J, C]`
    /// layout as one small matmul per tap (no transposes, which cost more
    /// than the convolution itself on the CPU).
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let out = self.taps(x, None).expect("a kernel has at least one tap");
        match &self.conv.bias {
            Some(b) => out + b.val().unsqueeze::<4>(),
            None => out,
        }
    }
}

/// `y[t] = x[t + d]`, zero where `t + d` falls outside the clip.
pub fn shift_time(x: Tensor<4>, d: isize) -> Tensor<4> {
    let [b, t, j, c] = x.dims();
    let s = d.unsigned_abs();
    if d == 0 {
        return x;
    }
    if s >= t {
        return x.zeros_like();
    }
    let zeros = Tensor::zeros([b, s, j, c], &x.device());
    if d > 0 {
        Tensor::cat(vec![x.narrow(1, s, t - s), zeros], 1)
    } else {
        Tensor::cat(vec![zeros, x.narrow(1, 0, t - s)], 1)
    }
}

/// STConv = SkelConv + TempConv, both reading the same input.
#[derive(Module, Debug)]
pub struct StConv {
    pub skel: SkelConv,
    pub temp: TempConv,
}

impl StConv {
    pub fn init(channels: usize, kernel_size: usize, level: &PoolLevel, device: &Device) -> Self {
        StConv {
            skel: SkelConvConfig { channels }.init(level, device),
            temp: TempConvConfig { channels, kernel_size }.init(device),
        }
    }

    /// `SkelConv(x) + TempConv(x)`, with Θ1 and the centre tap (both read
    /// joint j at frame t) fused into one matmul. Equal to the sum of the two modules.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let (sk, tc) = (&self.skel, &self.temp);
        let centre = (tc.conv.kernel_size - 1) / 2;
        let bias = [sk.theta1.bias.as_ref(), tc.conv.bias.as_ref()]
            .into_iter()
            .flatten()
            .map(|b| b.val())
            .reduce(|a, b| a + b);
        let own = linear(x.clone(), sk.theta1.weight.val() + tc.tap(centre), bias);
        let neighbours = sk.adjacency.clone().unsqueeze::<4>().matmul(sk.theta2.forward(x.clone()));
        match tc.taps(x, Some(centre)) {
            Some(time) => own + neighbours + time,
            None => own + neighbours,
        }
    }
}

/// ResSTConv: `x + Dropout(STConv(GELU(STConv(GELU(x)))))` (no normalisation,
/// the official default).
#[derive(Module, Debug)]
pub struct ResStConv {
    pub conv1: StConv,
    pub conv2: StConv,
    pub dropout: Dropout,
}

#[derive(Debug, Clone)]
pub struct ResStConvConfig {
    pub channels: usize,
    pub kernel_size: usize,
    pub dropout: f64,
}

impl ResStConvConfig {
    pub fn init(&self, level: &PoolLevel, device: &Device) -> ResStConv {
        ResStConv {
            conv1: StConv::init(self.channels, self.kernel_size, level, device),
            conv2: StConv::init(self.channels, self.kernel_size, level, device),
            dropout: DropoutConfig::new(self.dropout).init(),
        }
    }
}

impl ResStConv {
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        // burn's gelu: x is shared (the residual), and copying it out for the fast
        // path costs more than it saves (burn-ndarray copies element by element).
        let h = self.conv1.forward(activation::gelu(x.clone()));
        let h = self.conv2.forward(gelu(h));
        x + self.dropout.forward(h)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vae::tests::{assert_close, device, to_vec};

    /// A path graph 0 - 1 - 2.
    const PATH3: PoolLevel = PoolLevel { names: &["a", "b", "c"], edges: &[(0, 1), (1, 2)], groups: &[] };

    fn set_linear(l: &mut Linear, w: Vec<f32>, b: Vec<f32>, dev: &Device) {
        let (i, o) = (l.weight.dims()[0], l.weight.dims()[1]);
        l.weight = burn::module::Param::from_data(TensorData::new(w, [i, o]), dev);
        l.bias = Some(burn::module::Param::from_data(TensorData::new(b, [o]), dev));
    }

    #[test]
    fn skel_conv_on_a_path_graph_matches_hand_computation() {
        let dev = device();
        let mut conv = SkelConvConfig { channels: 2 }.init(&PATH3, &dev);
        // Θ1 = identity, bias (1, 0); Θ2 = [[0, 1], [1, 0]] (swap), bias (0, 2). Weights are [in, out].
        set_linear(&mut conv.theta1, vec![1.0, 0.0, 0.0, 1.0], vec![1.0, 0.0], &dev);
        set_linear(&mut conv.theta2, vec![0.0, 1.0, 1.0, 0.0], vec![0.0, 2.0], &dev);
        let h = [[1.0f32, 2.0], [3.0, 4.0], [5.0, 6.0]];
        let x = Tensor::<4>::from_data(TensorData::new(h.concat(), [1, 1, 3, 2]), &dev);
        let y = to_vec(conv.forward(x));
        // Θ2 h_n = (h_n1, h_n0 + 2): (2, 3), (4, 5), (6, 7).
        let t2 = [[2.0f32, 3.0], [4.0, 5.0], [6.0, 7.0]];
        let mean = |ns: &[usize], k: usize| ns.iter().map(|&n| t2[n][k]).sum::<f32>() / ns.len() as f32;
        let hoods: [&[usize]; 3] = [&[0, 1], &[0, 1, 2], &[1, 2]];
        let mut want = Vec::new();
        for (j, ns) in hoods.iter().enumerate() {
            want.push(h[j][0] + 1.0 + mean(ns, 0));
            want.push(h[j][1] + mean(ns, 1));
        }
        // Joint 0: (1+1+3, 2+4) = (5, 6); joint 1: (3+1+4, 4+5) = (8, 9).
        assert_close(&y[..4], &[5.0, 6.0, 8.0, 9.0], 1e-5);
        assert_close(&y, &want, 1e-5);
    }

    #[test]
    fn temp_conv_shares_weights_across_joints() {
        let dev = device();
        let conv = TempConvConfig { channels: 4, kernel_size: 3 }.init(&dev);
        // Joints 0 and 2 carry the same sequence, joint 1 another one.
        let (t, j, c) = (8, 3, 4);
        let mut data = vec![0.0f32; t * j * c];
        for ti in 0..t {
            for ci in 0..c {
                let v = ((ti * 7 + ci * 3) as f32).sin();
                data[(ti * j) * c + ci] = v;
                data[(ti * j + 1) * c + ci] = v * 0.3 - 1.0;
                data[(ti * j + 2) * c + ci] = v;
            }
        }
        let y = conv.forward(Tensor::<4>::from_data(TensorData::new(data, [1, t, j, c]), &dev));
        assert_eq!(y.dims(), [1, t, j, c]);
        let y = to_vec(y);
        for ti in 0..t {
            let at = |jj: usize| &y[(ti * j + jj) * c..(ti * j + jj + 1) * c];
            assert_eq!(at(0), at(2), "frame {ti}");
            assert_ne!(at(0), at(1));
        }
    }

    #[test]
    fn temp_conv_equals_burns_conv1d_and_st_conv_its_parts() {
        let dev = device();
        let (b, t, j, c) = (2, 9, 3, 4);
        let x = Tensor::<4>::random([b, t, j, c], burn::tensor::Distribution::Normal(0.0, 1.0), &dev);
        for k in [1, 3, 5] {
            let tc = TempConvConfig { channels: c, kernel_size: k }.init(&dev);
            let seq = x.clone().permute([0, 2, 3, 1]).reshape([b * j, c, t]);
            let want = tc.conv.forward(seq).reshape([b, j, c, t]).permute([0, 3, 1, 2]);
            assert_close(&to_vec(tc.forward(x.clone())), &to_vec(want), 1e-5);
            let st = StConv::init(c, k, &PATH3, &dev);
            let parts = st.skel.forward(x.clone()) + st.temp.forward(x.clone());
            assert_close(&to_vec(st.forward(x.clone())), &to_vec(parts), 1e-5);
        }
    }

    #[test]
    fn temp_conv_pads_with_zeros_at_both_ends() {
        let dev = device();
        let mut conv = TempConvConfig { channels: 1, kernel_size: 3 }.init(&dev);
        // Kernel (1, 2, 3) on [x_{t-1}, x_t, x_{t+1}], bias 0.5.
        conv.conv.weight = burn::module::Param::from_data(TensorData::new(vec![1.0f32, 2.0, 3.0], [1, 1, 3]), &dev);
        conv.conv.bias = Some(burn::module::Param::from_data(TensorData::new(vec![0.5f32], [1]), &dev));
        let x = Tensor::<4>::from_data(TensorData::new(vec![1.0f32, 2.0, 3.0, 4.0], [1, 4, 1, 1]), &dev);
        let y = to_vec(conv.forward(x));
        assert_close(&y, &[0.5 + 2.0 + 6.0, 0.5 + 1.0 + 4.0 + 9.0, 0.5 + 2.0 + 6.0 + 12.0, 0.5 + 3.0 + 8.0], 1e-5);
    }
}
