//! Skeleto-temporal pooling and unpooling (`models/skeleton/pool.py`).
//!
//! Tensors are `[B, T, J, C]`. Pooling averages every group of finer joints
//! and halves time; unpooling copies every pooled joint back to the finer
//! joints of its group (summing where groups overlap) and doubles time.

use burn::module::Module;
use burn::tensor::{Device, Tensor, TensorData};

use crate::skeleton::PoolLevel;

/// STPool: skeleton pooling matrix `[J_out, J_in]`, then AvgPool1d(2, 2) in time.
#[derive(Module, Debug)]
pub struct StPool {
    /// Rows average the joints of a group (a constant).
    pub matrix: Tensor<2>,
}

impl StPool {
    /// Pool from `fine_len` joints to the joints of `coarse`.
    pub fn new(coarse: &PoolLevel, fine_len: usize, device: &Device) -> Self {
        let m = coarse.pool_matrix(fine_len);
        StPool { matrix: Tensor::from_data(TensorData::new(m, [coarse.len(), fine_len]), device) }
    }

    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let pooled = self.matrix.clone().unsqueeze::<4>().matmul(x);
        avg_pool_time(pooled)
    }
}

/// STUnpool: 0/1 unpooling matrix `[J_in, J_out]`, then linear upsampling ×2 in time.
#[derive(Module, Debug)]
pub struct StUnpool {
    pub matrix: Tensor<2>,
}

impl StUnpool {
    /// Unpool from the joints of `coarse` to `fine_len` joints.
    pub fn new(coarse: &PoolLevel, fine_len: usize, device: &Device) -> Self {
        let m = coarse.unpool_matrix(fine_len);
        StUnpool { matrix: Tensor::from_data(TensorData::new(m, [fine_len, coarse.len()]), device) }
    }

    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let unpooled = self.matrix.clone().unsqueeze::<4>().matmul(x);
        upsample_time(unpooled)
    }
}

/// AvgPool1d(kernel 2, stride 2) over time (dim 1); an odd last frame is dropped, as in torch.
pub fn avg_pool_time(x: Tensor<4>) -> Tensor<4> {
    let [b, t, j, c] = x.dims();
    let half = t / 2;
    let x = if t % 2 == 1 { x.narrow(1, 0, 2 * half) } else { x };
    x.reshape([b, half, 2, j * c]).mean_dim(2).reshape([b, half, j, c])
}

/// Time ×2 by linear interpolation, as torch's
/// `nn.Upsample(scale_factor=2, mode="linear", align_corners=False)`.
///
/// Output frame `o` samples the input at `(o + 0.5) / 2 - 0.5`, clamped to
/// `[0, T - 1]`: frame `2i` is `0.75 x_i + 0.25 x_{i-1}` and frame `2i + 1` is
/// `0.75 x_i + 0.25 x_{i+1}`, with the neighbours outside the clip replaced
/// by the edge frames (which then reproduce `x_0` and `x_{T-1}` exactly).
pub fn upsample_time(x: Tensor<4>) -> Tensor<4> {
    let [b, t, j, c] = x.dims();
    if t == 1 {
        return Tensor::cat(vec![x.clone(), x], 1);
    }
    let first = x.clone().narrow(1, 0, 1);
    let last = x.clone().narrow(1, t - 1, 1);
    let prev = Tensor::cat(vec![first, x.clone().narrow(1, 0, t - 1)], 1);
    let next = Tensor::cat(vec![x.clone().narrow(1, 1, t - 1), last], 1);
    let even = x.clone() * 0.75 + prev * 0.25;
    let odd = x * 0.75 + next * 0.25;
    // Interleave: [B, T, 2, J, C] -> [B, 2T, J, C].
    Tensor::stack::<5>(vec![even, odd], 2).reshape([b, 2 * t, j, c])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::skeleton::HUMANML3D_TOPOLOGY;
    use crate::vae::tests::{assert_close, device, to_vec};

    #[test]
    fn pool_and_unpool_matrices_equal_the_tables() {
        let dev = device();
        let levels = HUMANML3D_TOPOLOGY.levels;
        for (coarse, fine) in [(&levels[1], 22usize), (&levels[2], 12)] {
            let pool = to_vec(StPool::new(coarse, fine, &dev).matrix);
            let unpool = to_vec(StUnpool::new(coarse, fine, &dev).matrix);
            for (k, group) in coarse.groups.iter().enumerate() {
                for j in 0..fine {
                    let inside = group.contains(&j);
                    let want = if inside { 1.0 / group.len() as f32 } else { 0.0 };
                    assert_eq!(pool[k * fine + j], want, "pool row {k} col {j}");
                    assert_eq!(unpool[j * coarse.len() + k], inside as u8 as f32, "unpool {j} {k}");
                }
            }
        }
        // Spot checks against models/skeleton/pool.py: chest = (9, 6, 12, 13, 14), head = (6, 11).
        let pool = to_vec(StPool::new(&levels[1], 22, &dev).matrix);
        assert_eq!(pool[6 * 22 + 13], 0.2);
        let pool = to_vec(StPool::new(&levels[2], 12, &dev).matrix);
        assert_eq!(pool[6 * 12 + 11], 0.5);
        assert_eq!(pool[6 * 12 + 6], 0.5);
    }

    #[test]
    fn st_pool_averages_groups_and_frame_pairs() {
        let dev = device();
        let level = &HUMANML3D_TOPOLOGY.levels[2];
        // Joint j at frame t holds 100 t + j.
        let data: Vec<f32> = (0..4).flat_map(|t| (0..12).map(move |j| (100 * t + j) as f32)).collect();
        let x = Tensor::<4>::from_data(TensorData::new(data, [1, 4, 12, 1]), &dev);
        let y = StPool::new(level, 12, &dev).forward(x);
        assert_eq!(y.dims(), [1, 2, 7, 1]);
        let y = to_vec(y);
        // Head (6, 11) over frames (0, 1): 50 + 8.5; root (0, 1, 3, 5) over frames (2, 3): 250 + 2.25.
        assert_close(&[y[6], y[7]], &[58.5, 252.25], 1e-4);
    }

    #[test]
    fn upsample_matches_torch_linear_align_corners_false() {
        let dev = device();
        // torch: nn.Upsample(scale_factor=2, mode="linear")(tensor([[[1., 2., 4., 8.]]]))
        // = [1.0, 1.25, 1.75, 2.5, 3.5, 5.0, 7.0, 8.0].
        let x = Tensor::<4>::from_data(TensorData::new(vec![1.0f32, 2.0, 4.0, 8.0], [1, 4, 1, 1]), &dev);
        let y = to_vec(upsample_time(x));
        assert_close(&y, &[1.0, 1.25, 1.75, 2.5, 3.5, 5.0, 7.0, 8.0], 1e-6);
        // One frame: constant. Two joints and two channels keep their own sequences.
        let x = Tensor::<4>::from_data(TensorData::new(vec![3.0f32], [1, 1, 1, 1]), &dev);
        assert_close(&to_vec(upsample_time(x)), &[3.0, 3.0], 1e-6);
        let data: Vec<f32> = vec![0.0, 10.0, 20.0, 30.0, 4.0, 14.0, 24.0, 34.0];
        let x = Tensor::<4>::from_data(TensorData::new(data, [1, 2, 2, 2]), &dev);
        let y = to_vec(upsample_time(x));
        // Joint 0 channel 0: frames (0, 4) -> (0, 1, 3, 4).
        let j0c0: Vec<f32> = (0..4).map(|t| y[t * 4]).collect();
        assert_close(&j0c0, &[0.0, 1.0, 3.0, 4.0], 1e-6);
        let j1c1: Vec<f32> = (0..4).map(|t| y[t * 4 + 3]).collect();
        assert_close(&j1c1, &[30.0, 31.0, 33.0, 34.0], 1e-6);
    }

    #[test]
    fn avg_pool_halves_time() {
        let dev = device();
        let x = Tensor::<4>::from_data(TensorData::new(vec![1.0f32, 3.0, 5.0, 9.0, 7.0], [1, 5, 1, 1]), &dev);
        assert_close(&to_vec(avg_pool_time(x)), &[2.0, 7.0], 1e-6);
    }
}
