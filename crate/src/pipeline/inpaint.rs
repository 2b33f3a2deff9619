//! Inpainting in the latent: tokens of a source motion are kept and the rest
//! is regenerated under a prompt. SALAD's latent has a token per 4 frames and
//! body part, so "keep frames 0-40" (in-betweening, continuing, replacing a
//! middle part) and "keep the legs" are both sets of tokens. After every DDIM
//! step the kept tokens are replaced by the source latent noised to the step
//! the sampler lands on, as diffusers' inpainting pipelines do with
//! `add_noise`; the network sees the whole sequence at every step, so what it
//! regenerates joins what is kept. The last step lands on the clean source.
//! A source longer than one window is inpainted window after window
//! ([`super::inpaint_long`]).

use super::request::GenerateRequest;
use super::sample::{GenerateJob, Job, Latents, SplitStep};
use super::{Salad, SaladError};
use crate::motion::Features;
use burn::tensor::{Tensor, TensorData};
use serde::{Deserialize, Serialize};

/// The seven body parts of the latent, in token order.
pub const PART_NAMES: [&str; 7] = ["root", "left_leg", "right_leg", "spine", "left_arm", "right_arm", "head"];

/// Body parts by name, or a group: `legs`, `arms`, `lower` (root and legs),
/// `upper` (spine, arms and head).
pub fn parse_part(name: &str) -> Result<Vec<usize>, SaladError> {
    let n = name.trim().to_lowercase().replace([' ', '-'], "_");
    Ok(match n.as_str() {
        "legs" => vec![1, 2],
        "arms" => vec![4, 5],
        "lower" => vec![0, 1, 2],
        "upper" => vec![3, 4, 5, 6],
        _ => vec![PART_NAMES.iter().position(|&p| p == n).ok_or_else(|| {
            SaladError::Argument(format!(
                "unknown body part {name:?}; parts are {}, or legs, arms, lower, upper",
                PART_NAMES.join(", ")
            ))
        })?],
    })
}

/// Frame ranges as `START-END[,START-END...]` (half-open, 20 fps frames).
pub fn parse_frame_ranges(s: &str) -> Result<Vec<[usize; 2]>, SaladError> {
    s.split(',')
        .filter(|r| !r.trim().is_empty())
        .map(|r| {
            let bad = || SaladError::Argument(format!("frame range {r:?} is not START-END (frames at 20 fps)"));
            let (a, b) = r.trim().split_once('-').ok_or_else(bad)?;
            Ok([a.trim().parse().map_err(|_| bad())?, b.trim().parse().map_err(|_| bad())?])
        })
        .collect()
}

/// What of the source to keep: whole frames, and body parts over all frames.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Keep {
    /// Half-open frame ranges `[start, end)` at 20 fps.
    #[serde(default)]
    pub frames: Vec<[usize; 2]>,
    /// Body parts ([`parse_part`] names).
    #[serde(default)]
    pub parts: Vec<String>,
    /// Kept tokens this close (in tokens) to a regenerated frame are blended,
    /// the source's share rising linearly away from the seam.
    #[serde(default)]
    pub blend: usize,
    /// Every step but the last is run this many more times, its result noised
    /// back up in between (RePaint's resampling), so what is regenerated
    /// agrees better with what is kept; each costs one more pass of the steps.
    #[serde(default)]
    pub resample: usize,
}

/// The most extra passes of [`Keep::resample`].
pub const MAX_RESAMPLE: usize = 4;

/// Denoiser passes of a window of `steps` steps, each but the last run `1 + resample` times.
pub(crate) fn passes(steps: usize, resample: usize) -> usize {
    steps + resample * steps.saturating_sub(1)
}

impl Keep {
    /// Kept tokens `[T · 7]` (1 kept, 0 regenerated) for a motion of `frames`
    /// frames; a range covers every token it touches. Errors name the range or
    /// part that is wrong, an empty keep set, and a keep set with nothing left
    /// to regenerate.
    pub fn mask(&self, frames: usize) -> Result<Vec<f32>, SaladError> {
        let t = frames / 4;
        let mut kept = vec![false; t];
        for &[a, b] in &self.frames {
            if a >= b || b > frames {
                return Err(SaladError::Argument(format!(
                    "kept frames {a}-{b} are not a range within the motion's {frames} frames"
                )));
            }
            kept[a / 4..b.div_ceil(4).min(t)].fill(true);
        }
        let mut m = vec![0f32; t * 7];
        for tok in (0..t).filter(|&k| kept[k]) {
            // Distance to the nearest regenerated token.
            let d = (0..t).filter(|&k| !kept[k]).map(|k| k.abs_diff(tok)).min().unwrap_or(usize::MAX);
            let share = if d > self.blend { 1.0 } else { d as f32 / (self.blend + 1) as f32 };
            m[tok * 7..(tok + 1) * 7].fill(share);
        }
        for name in &self.parts {
            for p in parse_part(name)? {
                (0..t).for_each(|tok| m[tok * 7 + p] = 1.0);
            }
        }
        if self.resample > MAX_RESAMPLE {
            return Err(SaladError::Argument(format!(
                "resample takes 0 to {MAX_RESAMPLE} extra passes, got {}",
                self.resample
            )));
        }
        if !kept.contains(&true) && self.parts.is_empty() {
            return Err(SaladError::Argument("nothing is kept: give frames or body parts to keep".into()));
        }
        if m.iter().all(|&v| v == 1.0) {
            return Err(SaladError::Argument("everything is kept: nothing is left to regenerate".into()));
        }
        Ok(m)
    }
}

/// Regenerate what `keep` does not hold of a source latent under `generate`'s
/// prompt; its `frames` must be the source's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InpaintRequest {
    #[serde(flatten)]
    pub generate: GenerateRequest,
    pub keep: Keep,
}

/// One window's generation whose kept tokens follow the noised source after each step.
pub struct InpaintWindow {
    inner: GenerateJob,
    /// Source latent [1, T, 7, C], its noise, and the kept-token mask [1, T, 7, 1].
    source: Tensor<4>,
    noise: Tensor<4>,
    mask: Tensor<4>,
    /// Extra passes of each step ([`Keep::resample`]), this step's pass, passes done,
    /// and the seed of the noise that steps back.
    resample: usize,
    pass: usize,
    passes: usize,
    seed: u64,
}

impl InpaintWindow {
    /// Kept tokens from the source noised to timestep `t` (clean past the last step).
    fn hold(&mut self, t: Option<usize>) {
        let known = match t {
            Some(t) => self.inner.schedule().0.schedule.add_noise(self.source.clone(), self.noise.clone(), &[t]),
            None => self.source.clone(),
        };
        let z = self.inner.z.clone();
        self.inner.z = known * self.mask.clone() + z * (self.mask.clone().neg() + 1.0);
    }

    /// The timestep the running step lands on (inner `None`: past the last, clean);
    /// `None` once the window is done.
    fn landing(&self) -> Option<Option<usize>> {
        let (ddim, i) = self.inner.schedule();
        ddim.timesteps.get(i).map(|&t| ddim.prev(t))
    }

    /// After a pass of the running step: hold the kept tokens, and step back for
    /// the next pass if one is left.
    fn stepped(&mut self, landing: Option<usize>) {
        self.hold(landing);
        self.passes += 1;
        if self.pass == self.resample || landing.is_none() {
            self.pass = 0;
            return;
        }
        self.pass += 1;
        let (_, next) = self.inner.schedule();
        let [_, t, _, c] = self.inner.z.dims();
        let key = (next as u64) << 8 | self.pass as u64;
        let noise = super::sample::initial_noise(
            self.seed ^ key.wrapping_mul(0x9E37_79B9_7F4A_7C15),
            t,
            c,
            &self.inner.z.device(),
        );
        self.inner.step_back(noise);
    }
}

impl Job for InpaintWindow {
    fn step(&mut self, s: &Salad) {
        let Some(landing) = self.landing() else { return };
        self.inner.step(s);
        self.stepped(landing);
    }

    fn done(&self) -> usize {
        self.passes
    }

    fn total(&self) -> usize {
        passes(self.inner.total(), self.resample)
    }

    fn latents(self) -> Vec<Latents> {
        self.inner.latents()
    }
}

impl SplitStep for InpaintWindow {
    fn pending(&mut self, s: &Salad) -> Option<(Tensor<4>, usize, Vec<usize>)> {
        self.inner.pending(s)
    }

    fn conditional_velocity(&mut self, s: &Salad) -> Option<Tensor<4>> {
        self.inner.conditional_velocity(s)
    }

    fn guided_update(&mut self, vc: Tensor<4>, vu: Tensor<4>) -> Result<(), SaladError> {
        let Some(landing) = self.landing() else { return Ok(()) };
        self.inner.guided_update(vc, vu)?;
        self.stepped(landing);
        Ok(())
    }
}

impl Salad {
    /// The VAE's posterior mean `[1, N/4, 7, C]` of a motion's RAW features
    /// (cropped to a multiple of 4 frames): what an inpainting keeps of it.
    pub fn encode(&self, features: &Features) -> Result<Tensor<4>, SaladError> {
        if features.frames() < 4 {
            return Err(SaladError::Argument(format!(
                "a motion of {} frames is too short to encode",
                features.frames()
            )));
        }
        Ok(crate::vae::encode_features(&self.vae, features, &self.normalizer)?)
    }

    /// The latent tokens of an inpainting's source, checked against the request's `frames`.
    pub(crate) fn source_tokens(&self, source: &Tensor<4>, frames: usize) -> Result<usize, SaladError> {
        let [b, t, parts, c] = source.dims();
        if b != 1 || parts != 7 || c != self.vae.config.latent_dim || t * 4 != frames {
            return Err(SaladError::Argument(format!(
                "the source latent is {b}×{t}×{parts}×{c}; a {frames}-frame request needs 1×{}×7×{}",
                frames / 4,
                self.vae.config.latent_dim
            )));
        }
        Ok(t)
    }

    /// One window's inpainting: `mask` `[T · 7]` holds each token's share of the
    /// source (1 kept, 0 regenerated), `resample` as [`Keep::resample`]; `g.frames`
    /// must be the source's and within one window.
    pub(crate) fn start_inpaint_window(
        &self,
        source: Tensor<4>,
        mask: Vec<f32>,
        resample: usize,
        g: &GenerateRequest,
    ) -> Result<InpaintWindow, SaladError> {
        self.check(g)?;
        let t = self.source_tokens(&source, g.frames)?;
        if mask.len() != t * 7 {
            return Err(SaladError::Argument(format!(
                "a {t}-token window needs {} mask values, got {}",
                t * 7,
                mask.len()
            )));
        }
        let device = self.device();
        let mask = Tensor::<4>::from_data(TensorData::new(mask, [1, t, 7, 1]), &device);
        // The generation's own initial noise also noises the kept tokens.
        let inner = self.start_generate(g)?;
        let (noise, first) = (inner.z.clone(), inner.schedule().0.timesteps[0]);
        let mut job = InpaintWindow { inner, source, noise, mask, resample, pass: 0, passes: 0, seed: g.seed };
        job.hold(Some(first));
        Ok(job)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keep_sets_become_token_masks() {
        let k = Keep { frames: vec![[0, 9]], ..Keep::default() };
        let m = k.mask(16).unwrap();
        assert!(m[..21].iter().all(|&v| v == 1.0) && m[21..].iter().all(|&v| v == 0.0), "frames 0-9 touch tokens 0-2");
        let ramp = Keep { blend: 2, ..k.clone() }.mask(16).unwrap();
        assert_eq!([ramp[0], ramp[7], ramp[14], ramp[21]], [1.0, 2.0 / 3.0, 1.0 / 3.0, 0.0], "a ramp into the seam");
        let k = Keep { parts: vec!["legs".into(), "root".into()], blend: 2, ..Keep::default() };
        let m = k.mask(8).unwrap();
        assert_eq!(&m[..7], &[1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0]);
        assert_eq!(m[..7], m[7..]);
        let err = |k: Keep, frames: usize| k.mask(frames).unwrap_err().to_string();
        assert!(err(Keep::default(), 16).contains("nothing is kept"));
        assert!(err(Keep { frames: vec![[0, 16]], ..Keep::default() }, 16).contains("nothing is left"));
        assert!(err(Keep { frames: vec![[8, 40]], ..Keep::default() }, 16).contains("8-40"));
        assert!(err(Keep { frames: vec![[5, 5]], ..Keep::default() }, 16).contains("5-5"));
        assert!(err(Keep { parts: vec!["tail".into()], ..Keep::default() }, 16).contains("\"tail\""));
        assert_eq!(parse_frame_ranges("0-40, 150-196").unwrap(), vec![[0, 40], [150, 196]]);
        assert!(parse_frame_ranges("0:40").unwrap_err().to_string().contains("0:40"));
        assert!(parse_frame_ranges("-4-8").is_err());
        assert_eq!(parse_part("Left arm").unwrap(), vec![4]);
    }
}
