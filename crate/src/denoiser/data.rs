//! Training data of the denoiser: each clip's VAE posterior (computed once)
//! and its captions, batched with padding and masks.

use crate::data::balance::{first_past, running_sums};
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
    /// Relative chance of being drawn ([`crate::data::balance`]); 1 for every clip draws uniformly.
    pub weight: f64,
}

impl LatentClip {
    /// The largest |μ| + 3σ over the clip: how far out its posterior reaches
    /// (NaN if any value is).
    pub fn reach(&self) -> f32 {
        self.mu.iter().zip(&self.logvar).map(|(m, lv)| m.abs() + 3.0 * (0.5 * lv).exp()).fold(0.0, |a, v| {
            if v > a || v.is_nan() {
                v
            } else {
                a
            }
        })
    }
}

/// Indices of the clips whose posterior reaches past `limit` (max |μ| + 3σ;
/// about 3 under the prior) or is not finite: a broken take (a 180° flip in
/// one frame) can encode to σ in the thousands, and its v-target then
/// dominates whatever batch draws it.
pub fn far_from_prior(clips: &[LatentClip], limit: f32) -> Vec<usize> {
    clips.iter().enumerate().filter(|(_, c)| c.reach().is_nan() || c.reach() > limit).map(|(i, _)| i).collect()
}

/// Encode every clip (cropped to a multiple of 4 frames, at most 196) with the VAE.
pub fn encode_clips(
    vae: &Vae,
    clips: &[Clip],
    normalizer: &Normalizer,
    device: &Device,
) -> Result<Vec<LatentClip>, crate::vae::VaeError> {
    let dim = normalizer.dim();
    clips
        .iter()
        .map(|c| {
            let n = (c.features.frames().min(MAX_FRAMES) / 4) * 4;
            let f = crate::motion::Features { dim, data: c.features.data[..n * dim].to_vec() };
            let x = Tensor::<3>::from_data(TensorData::new(normalizer.normalize(&f).data, [1, n, dim]), device);
            let (mu, logvar) = vae.encode(x)?;
            let v = |t: Tensor<4>| {
                t.into_data().try_to_vec::<f32>().map_err(|e| crate::vae::VaeError::Shape(format!("{}: {e:?}", c.name)))
            };
            Ok(LatentClip {
                frames: n / 4,
                mu: v(mu)?,
                logvar: v(logvar)?,
                captions: c.captions.iter().map(|l| l.caption.clone()).collect(),
                weight: 1.0,
            })
        })
        .collect()
}

/// How far a set of encoded clips sits from the prior N(0, I): the
/// denoiser's v-target scales with |z|, so one clip with a posterior far out
/// gives single batches a loss hundreds of times the rest.
#[derive(Debug, Clone)]
pub struct LatentStats {
    /// Root mean square of the posterior means, and mean posterior σ.
    pub mu_rms: f32,
    pub sigma_mean: f32,
    /// Clips by their largest |μ| + 3σ, largest first: (clip index, that value).
    pub worst: Vec<(usize, f32)>,
}

impl LatentStats {
    pub fn of(clips: &[LatentClip], top: usize) -> Self {
        let (mut sq, mut sig, mut n) = (0f64, 0f64, 0usize);
        let mut worst: Vec<(usize, f32)> = clips
            .iter()
            .enumerate()
            .map(|(i, c)| {
                for (&m, &lv) in c.mu.iter().zip(&c.logvar) {
                    (sq, sig, n) = (sq + (m as f64).powi(2), sig + (0.5 * lv).exp() as f64, n + 1);
                }
                (i, c.reach())
            })
            .collect();
        worst.sort_by(|a, b| b.1.total_cmp(&a.1));
        worst.truncate(top);
        let n = n.max(1) as f64;
        LatentStats { mu_rms: (sq / n).sqrt() as f32, sigma_mean: (sig / n) as f32, worst }
    }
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
/// bucket pads little (a batch is as long as its longest clip). A bucket is
/// drawn by its clips' summed weight and a clip within it by its own, so
/// every clip is drawn in proportion to its [`LatentClip::weight`].
pub struct LengthBuckets {
    buckets: Vec<Vec<usize>>,
    /// Running sums of the clip weights in each bucket, and of the buckets'
    /// totals; both empty when all weights are equal.
    cumulative: Vec<Vec<f64>>,
    bucket_sums: Vec<f64>,
}

impl LengthBuckets {
    pub fn new(clips: &[LatentClip], n: usize) -> Self {
        let mut order: Vec<usize> = (0..clips.len()).collect();
        order.sort_by_key(|&i| clips[i].frames);
        let n = n.clamp(1, clips.len().max(1));
        let size = order.len().div_ceil(n).max(1);
        let buckets: Vec<Vec<usize>> = order.chunks(size).map(<[usize]>::to_vec).collect();
        let uniform = clips.windows(2).all(|w| w[0].weight == w[1].weight);
        let cumulative: Vec<Vec<f64>> = if uniform {
            Vec::new()
        } else {
            buckets.iter().map(|b| running_sums(b.iter().map(|&i| clips[i].weight))).collect()
        };
        let bucket_sums = running_sums(cumulative.iter().map(|c| c.last().copied().unwrap_or(0.0)));
        LengthBuckets { buckets, cumulative, bucket_sums }
    }

    /// `b` clip indices from one random bucket (weighted by its size, or by its clips' weights).
    pub fn pick(&self, b: usize, rng: &mut ChaCha8Rng) -> Vec<usize> {
        if self.cumulative.is_empty() {
            let total: usize = self.buckets.iter().map(Vec::len).sum();
            let (mut r, mut k) = (rng.random_range(0..total.max(1)), 0);
            while k + 1 < self.buckets.len() && r >= self.buckets[k].len() {
                r -= self.buckets[k].len();
                k += 1;
            }
            let bucket = &self.buckets[k];
            return (0..b).map(|_| bucket[rng.random_range(0..bucket.len())]).collect();
        }
        let k = first_past(&self.bucket_sums, rng.random());
        let (bucket, sums) = (&self.buckets[k], &self.cumulative[k]);
        (0..b).map(|_| bucket[first_past(sums, rng.random())]).collect()
    }
}

/// Sample a batch: clips from one length bucket, one random caption each
/// (dropped to "" with probability `drop`), latents sampled from the posterior.
pub fn sample_batch(
    clips: &[LatentClip],
    buckets: &LengthBuckets,
    b: usize,
    channels: usize,
    drop: f64,
    rng: &mut ChaCha8Rng,
    device: &Device,
) -> Batch {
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
pub fn text_batch(
    cache: &FeatureCache,
    captions: &[String],
    device: &Device,
) -> Result<(Tensor<3>, Vec<usize>), crate::text::TextError> {
    let refs: Vec<&str> = captions.iter().map(String::as_str).collect();
    let (features, _) = cache.batch(&refs, device)?;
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
        LatentClip {
            weight: 1.0,
            frames,
            mu: vec![0.0; frames * 7],
            logvar: vec![0.0; frames * 7],
            captions: vec![format!("{frames}")],
        }
    }

    #[test]
    fn latent_stats_find_the_clip_far_from_the_prior() {
        let mut clips: Vec<LatentClip> = (10..14).map(clip).collect();
        clips[2].mu[5] = -40.0;
        clips[1].logvar[0] = 2.0f32.ln() * 2.0; // σ = 2
        let s = LatentStats::of(&clips, 2);
        assert_eq!(s.worst[0].0, 2);
        assert!((s.worst[0].1 - 43.0).abs() < 1e-4, "{s:?}");
        assert_eq!(s.worst[1], (1, 6.0));
        let n = (10..14).map(|f| f * 7).sum::<usize>() as f32;
        assert!((s.mu_rms - (1600.0 / n).sqrt()).abs() < 1e-4);
        assert!(s.sigma_mean > 1.0 && s.sigma_mean < 1.0 + 1.0 / n + 1e-5);
        assert_eq!(far_from_prior(&clips, 10.0), vec![2]);
        clips[0].logvar[3] = f32::NAN;
        assert_eq!(far_from_prior(&clips, 50.0), vec![0]);
        assert!(far_from_prior(&clips, f32::INFINITY) == vec![0], "NaN is never near");
    }

    #[test]
    fn length_buckets_pad_little_and_cover_every_clip() {
        let clips: Vec<LatentClip> = (10..50).map(clip).collect();
        let buckets = LengthBuckets::new(&clips, 4);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut seen = vec![0usize; clips.len()];
        for _ in 0..2000 {
            let p = buckets.pick(4, &mut rng);
            let (lo, hi) =
                (p.iter().map(|&i| clips[i].frames).min().unwrap(), p.iter().map(|&i| clips[i].frames).max().unwrap());
            assert!(hi - lo < 10, "one bucket spans 10 lengths: {lo}..{hi}");
            p.iter().for_each(|&i| seen[i] += 1);
        }
        // 8000 picks over 40 clips: 200 each on average.
        assert!(seen.iter().all(|&n| (120..290).contains(&n)), "{seen:?}");
        let b = sample_batch(&clips, &buckets, 3, 1, 0.0, &mut rng, &Device::default());
        assert_eq!(b.z.dims()[0], 3);
        assert_eq!(b.z.dims()[1], *b.lengths.iter().max().unwrap());
    }

    #[test]
    fn weighted_buckets_draw_each_clip_in_proportion_to_its_weight() {
        // Clips 0..20 weigh 1, 20..40 weigh 3, clip 5 weighs 0 and is never drawn.
        let mut clips: Vec<LatentClip> = (10..50).map(clip).collect();
        for (i, c) in clips.iter_mut().enumerate() {
            c.weight = if i == 5 {
                0.0
            } else if i < 20 {
                1.0
            } else {
                3.0
            };
        }
        let buckets = LengthBuckets::new(&clips, 4);
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let mut seen = vec![0usize; clips.len()];
        for _ in 0..4000 {
            buckets.pick(4, &mut rng).iter().for_each(|&i| seen[i] += 1);
        }
        assert_eq!(seen[5], 0);
        let (light, heavy): (usize, usize) = (seen[..20].iter().sum(), seen[20..].iter().sum());
        // Expected shares 19 : 60 of 16,000 picks.
        let share = heavy as f64 / (light + heavy) as f64;
        assert!((share - 60.0 / 79.0).abs() < 0.03, "heavy share {share}");
        assert!(seen[20..].iter().all(|&n| (380..860).contains(&n)), "{seen:?}");
    }
}
