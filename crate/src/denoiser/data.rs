//! Training data of the denoiser: each clip's VAE posterior (computed once)
//! and its captions, batched with padding and masks.

use crate::data::loader::Clip;
use crate::motion::normalize::Normalizer;
use crate::text::cache::FeatureCache;
use crate::vae::Vae;
use burn::tensor::{Device, Tensor, TensorData};
use rand::rngs::ChaCha8Rng;
use rand::RngExt;
use rand_distr::{Distribution, StandardNormal};

/// Longest motion, in frames (HumanML3D's 196 = 49 latent frames).
pub const MAX_FRAMES: usize = 196;

/// One clip in latent space.
pub struct LatentClip {
    /// Latent frames T.
    pub frames: usize,
    /// Posterior mean and log-variance, [T, 7, C] each.
    pub mu: Vec<f32>,
    pub logvar: Vec<f32>,
    pub captions: Vec<String>,
}

/// Encode every clip (cropped to a multiple of 4 frames, at most 196) with the VAE.
pub fn encode_clips(vae: &Vae, clips: &[Clip], normalizer: &Normalizer, device: &Device) -> Result<Vec<LatentClip>, String> {
    let dim = normalizer.dim();
    clips
        .iter()
        .map(|c| {
            let n = (c.features.frames().min(MAX_FRAMES) / 4) * 4;
            let f = crate::motion::Features { dim, data: c.features.data[..n * dim].to_vec() };
            let x = Tensor::<3>::from_data(TensorData::new(normalizer.normalize(&f).data, [1, n, dim]), device);
            let (mu, logvar) = vae.encode(x).map_err(|e| format!("{}: {e}", c.name))?;
            let v = |t: Tensor<4>| t.into_data().try_to_vec::<f32>().map_err(|e| format!("{e:?}"));
            Ok(LatentClip { frames: n / 4, mu: v(mu)?, logvar: v(logvar)?, captions: c.captions.iter().map(|l| l.caption.clone()).collect() })
        })
        .collect()
}

/// A training batch.
pub struct Batch {
    /// Reparameterised latents z = μ + σ ε, zero past each length, [B, T, 7, C].
    pub z: Tensor<4>,
    pub lengths: Vec<usize>,
    /// Captions ("" for the rows dropped to the unconditional prompt).
    pub captions: Vec<String>,
}

/// Clips grouped by length into equal-sized buckets: a batch drawn from one
/// bucket pads little (a batch is as long as its longest clip), and with
/// equal bucket sizes every clip stays equally likely.
pub struct LengthBuckets {
    buckets: Vec<Vec<usize>>,
}

impl LengthBuckets {
    pub fn new(clips: &[LatentClip], n: usize) -> Self {
        let mut order: Vec<usize> = (0..clips.len()).collect();
        order.sort_by_key(|&i| clips[i].frames);
        let n = n.clamp(1, clips.len().max(1));
        let size = order.len().div_ceil(n).max(1);
        LengthBuckets { buckets: order.chunks(size).map(<[usize]>::to_vec).collect() }
    }

    /// `b` clip indices from one random bucket (weighted by its size).
    pub fn pick(&self, b: usize, rng: &mut ChaCha8Rng) -> Vec<usize> {
        let total: usize = self.buckets.iter().map(Vec::len).sum();
        let (mut r, mut k) = (rng.random_range(0..total.max(1)), 0);
        while k + 1 < self.buckets.len() && r >= self.buckets[k].len() {
            r -= self.buckets[k].len();
            k += 1;
        }
        let bucket = &self.buckets[k];
        (0..b).map(|_| bucket[rng.random_range(0..bucket.len())]).collect()
    }
}

/// Sample a batch: clips from one length bucket, one random caption each
/// (dropped to "" with probability `drop`), latents sampled from the posterior.
pub fn sample_batch(clips: &[LatentClip], buckets: &LengthBuckets, b: usize, channels: usize, drop: f64, rng: &mut ChaCha8Rng, device: &Device) -> Batch {
    let picks = buckets.pick(b, rng);
    let t = picks.iter().map(|&i| clips[i].frames).max().unwrap_or(1);
    let per = 7 * channels;
    let mut z = vec![0f32; b * t * per];
    let mut captions = Vec::with_capacity(b);
    for (row, &i) in picks.iter().enumerate() {
        let c = &clips[i];
        for k in 0..c.frames * per {
            let eps: f32 = StandardNormal.sample(rng);
            z[row * t * per + k] = c.mu[k] + eps * (0.5 * c.logvar[k]).exp();
        }
        let cap = &c.captions[rng.random_range(0..c.captions.len())];
        captions.push(if rng.random::<f64>() < drop { String::new() } else { cap.clone() });
    }
    Batch {
        z: Tensor::from_data(TensorData::new(z, [b, t, 7, channels]), device),
        lengths: picks.iter().map(|&i| clips[i].frames).collect(),
        captions,
    }
}

/// Text features and token counts of a batch's captions from the cache.
pub fn text_batch(cache: &FeatureCache, captions: &[String], device: &Device) -> Result<(Tensor<3>, Vec<usize>), String> {
    let refs: Vec<&str> = captions.iter().map(String::as_str).collect();
    let (features, _) = cache.batch(&refs, device).map_err(|e| e.to_string())?;
    let lengths = refs.iter().map(|c| cache.ids(c).map(|i| i.len()).unwrap_or(0)).collect();
    Ok((features, lengths))
}

/// Mask [B, T, 1, 1] of valid latent frames.
pub fn frame_mask(lengths: &[usize], t: usize, device: &Device) -> Tensor<4> {
    let m: Vec<f32> = lengths.iter().flat_map(|&l| (0..t).map(move |i| if i < l { 1.0 } else { 0.0 })).collect();
    Tensor::from_data(TensorData::new(m, [lengths.len(), t, 1, 1]), device)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn clip(frames: usize) -> LatentClip {
        LatentClip { frames, mu: vec![0.0; frames * 7], logvar: vec![0.0; frames * 7], captions: vec![format!("{frames}")] }
    }

    #[test]
    fn length_buckets_pad_little_and_cover_every_clip() {
        let clips: Vec<LatentClip> = (10..50).map(clip).collect();
        let buckets = LengthBuckets::new(&clips, 4);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut seen = vec![0usize; clips.len()];
        for _ in 0..2000 {
            let p = buckets.pick(4, &mut rng);
            let (lo, hi) = (p.iter().map(|&i| clips[i].frames).min().unwrap(), p.iter().map(|&i| clips[i].frames).max().unwrap());
            assert!(hi - lo < 10, "one bucket spans 10 lengths: {lo}..{hi}");
            p.iter().for_each(|&i| seen[i] += 1);
        }
        // 8000 picks over 40 clips: 200 each on average.
        assert!(seen.iter().all(|&n| (120..290).contains(&n)), "{seen:?}");
        let b = sample_batch(&clips, &buckets, 3, 1, 0.0, &mut rng, &Device::default());
        assert_eq!(b.z.dims()[0], 3);
        assert_eq!(b.z.dims()[1], *b.lengths.iter().max().unwrap());
    }
}
