//! Reconstruction and its error: what validation reports.
//!
//! Every validation clip is evaluated whole, cropped to its longest prefix
//! that is a multiple of 4 frames, through the posterior mean (no sampling,
//! no dropout). MPJPE is the mean Euclidean distance over all frames and
//! joints between the joint positions recovered (`recover_from_ric`) from
//! the denormalised reconstruction and from the raw clip, in millimetres, as
//! `test_vae` of the official `utils/eval_t2m.py` (which weights every pose
//! equally, as here).

use burn::tensor::{Tensor, TensorData};
use serde::{Deserialize, Serialize};

use super::loss::{vae_loss, LossValues, LossWeights};
use super::model::{VaeOutput, TIME_DOWNSAMPLE};
use super::{Vae, VaeError};
use crate::motion::normalize::Normalizer;
use crate::motion::{recover_from_ric, Features};

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct ValStats {
    pub mpjpe_mm: f64,
    /// Loss terms through the posterior mean, averaged over clips.
    pub loss: LossValues,
    pub clips: usize,
    pub frames: usize,
}

/// Posterior-mean reconstruction of a RAW clip cropped to a multiple of 4
/// frames, denormalised; with the model output for the loss.
fn run(vae: &Vae, clip: &Features, norm: &Normalizer) -> Result<(Features, VaeOutput, Tensor<3>), VaeError> {
    let n = clip.frames() / TIME_DOWNSAMPLE * TIME_DOWNSAMPLE;
    let dim = clip.dim;
    if dim != norm.dim() {
        return Err(VaeError::Shape(format!("clip has {dim} channels, the normalizer {}", norm.dim())));
    }
    let cropped = Features { dim, data: clip.data[..n * dim].to_vec() };
    let device = vae.dist.weight.device();
    let x = Tensor::<3>::from_data(TensorData::new(norm.normalize(&cropped).data, [1, n, dim]), &device);
    let (mu, logvar) = vae.encode(x.clone())?;
    let recon = vae.decode(mu.clone())?;
    let data = recon.clone().into_data().try_into_vec_as::<f32>().map_err(|e| VaeError::Format(format!("{e:?}")))?;
    let out = VaeOutput { recon, mu, logvar };
    Ok((norm.denormalize(&Features { dim, data }), out, x))
}

/// Posterior-mean reconstruction of a RAW clip (cropped to a multiple of 4 frames), RAW out.
pub fn reconstruct(vae: &Vae, clip: &Features, norm: &Normalizer) -> Result<Features, VaeError> {
    Ok(run(vae, clip, norm)?.0)
}

/// Posterior mean `[1, N/4, 7, C]` of a RAW clip cropped to a multiple of 4
/// frames (the latents a denoiser is trained on).
pub fn encode_features(vae: &Vae, clip: &Features, norm: &Normalizer) -> Result<Tensor<4>, VaeError> {
    let n = clip.frames() / TIME_DOWNSAMPLE * TIME_DOWNSAMPLE;
    if clip.dim != norm.dim() {
        return Err(VaeError::Shape(format!("clip has {} channels, the normalizer {}", clip.dim, norm.dim())));
    }
    let x = norm.normalize(&Features { dim: clip.dim, data: clip.data[..n * clip.dim].to_vec() });
    let x = Tensor::<3>::from_data(TensorData::new(x.data, [1, n, clip.dim]), &vae.dist.weight.device());
    Ok(vae.encode(x)?.0)
}

/// Decodes latents `[B, T, 7, C]` to RAW clips of 4T frames, one per batch item.
pub fn decode_features(vae: &Vae, z: Tensor<4>, norm: &Normalizer) -> Result<Vec<Features>, VaeError> {
    let [b, ..] = z.dims();
    let x = vae.decode(z)?;
    let [_, n, dim] = x.dims();
    let data = x.into_data().try_into_vec_as::<f32>().map_err(|e| VaeError::Format(format!("{e:?}")))?;
    Ok((0..b)
        .map(|i| norm.denormalize(&Features { dim, data: data[i * n * dim..(i + 1) * n * dim].to_vec() }))
        .collect())
}

/// Mean per-joint position error in millimetres between two clips of the
/// same length, each pose aligned by its pelvis first (the official
/// `calculate_mpjpe`), so the drift of the integrated root path does not count.
pub fn mpjpe_mm(a: &Features, b: &Features, joints: usize) -> (f64, usize) {
    let (pa, pb) = (recover_from_ric(a, joints), recover_from_ric(b, joints));
    let mut sum = 0.0;
    for (fa, fb) in pa.iter().zip(&pb) {
        let (ra, rb) = (fa[0], fb[0]);
        for (ja, jb) in fa.iter().zip(fb) {
            let d: Vec<f64> = (0..3).map(|k| (ja[k] - ra[k]) - (jb[k] - rb[k])).collect();
            sum += (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        }
    }
    let poses = pa.len().min(pb.len());
    (1000.0 * sum / (poses * joints).max(1) as f64, poses)
}

/// MPJPE and loss of `vae` (not on an autodiff device) over RAW clips.
pub fn validate(
    vae: &Vae,
    clips: &[&Features],
    norm: &Normalizer,
    weights: &LossWeights,
) -> Result<ValStats, VaeError> {
    let joints = (norm.dim() + 1) / 12;
    let (mut err_sum, mut poses) = (0.0f64, 0usize);
    let mut loss = LossValues::default();
    let mut count = 0usize;
    for clip in clips {
        if clip.frames() < TIME_DOWNSAMPLE {
            continue;
        }
        let (recon, out, x) = run(vae, clip, norm)?;
        let n = recon.frames();
        let truth = Features { dim: clip.dim, data: clip.data[..n * clip.dim].to_vec() };
        let (e, p) = mpjpe_mm(&recon, &truth, joints);
        err_sum += e * p as f64;
        poses += p;
        loss.add(&vae_loss(&out, x, weights, joints).values());
        count += 1;
    }
    let loss = loss.scaled(1.0 / count.max(1) as f32);
    Ok(ValStats { mpjpe_mm: err_sum / poses.max(1) as f64, loss, clips: count, frames: poses })
}

#[cfg(all(test, not(target_arch = "wasm32")))]
mod tests {
    use super::*;

    #[test]
    fn encode_decode_features_round_trip_shapes() {
        let dev = crate::vae::tests::device();
        let vae = Vae::new(&crate::vae::VaeConfig::paper(), &dev).unwrap();
        let clip = crate::vae::train_tests::sine_clip(30, 0.0);
        let norm = Normalizer::fit(&[&clip], 22).unwrap();
        let z = encode_features(&vae, &clip, &norm).unwrap();
        assert_eq!(z.dims(), [1, 7, 7, 32]);
        let out = decode_features(&vae, z, &norm).unwrap();
        assert_eq!((out.len(), out[0].frames(), out[0].dim), (1, 28, 263));
        assert_eq!(out[0], reconstruct(&vae, &clip, &norm).unwrap());
    }

    #[test]
    fn mpjpe_is_root_aligned() {
        let clip = crate::vae::train_tests::sine_clip(8, 0.0);
        assert_eq!(mpjpe_mm(&clip, &clip, 22).0, 0.0);
        // Raising the whole body by 1 cm (root height and every ric height) costs nothing...
        let mut up = clip.clone();
        for t in 0..up.frames() {
            up.data[t * 263 + 3] += 0.01;
            for j in 0..21 {
                up.data[t * 263 + 4 + 3 * j + 1] += 0.01;
            }
        }
        assert!(mpjpe_mm(&clip, &up, 22).0 < 1e-3, "float rounding only");
        // ...raising the 21 joints but not the pelvis moves 21 of 22 joints by 1 cm.
        let mut limbs = clip.clone();
        for t in 0..limbs.frames() {
            for j in 0..21 {
                limbs.data[t * 263 + 4 + 3 * j + 1] += 0.01;
            }
        }
        let (e, poses) = mpjpe_mm(&clip, &limbs, 22);
        assert_eq!(poses, 8);
        assert!((e - 10.0 * 21.0 / 22.0).abs() < 1e-3, "{e}");
    }
}
