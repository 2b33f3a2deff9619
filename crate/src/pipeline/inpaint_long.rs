//! Inpainting a source of any length up to `Limits::max_long_frames` (120 s). The
//! denoiser sees at most `Limits::max_frames` (9.8 s), so a longer source is
//! inpainted window after window, as a timeline is made ([`super::timeline`]):
//! each window after the first keeps the tokens it shares with the one before
//! as that one left them, beside what the caller keeps of its own stretch of
//! the source, and regenerates the rest. The windows' latents join into one
//! sequence that the VAE decodes at once, so no seam is blended.

use super::inpaint::{passes, InpaintRequest, InpaintWindow};
use super::request::{GenerateRequest, Motion};
use super::sample::{Job, Latents, SplitStep};
use super::timeline::OVERLAP_TOKENS;
use super::{Progress, Salad, SaladError};
use crate::text::Tokens;
use burn::tensor::Tensor;

/// Token spans `[start, end)` of the windows over a `t`-token source: each at
/// most `max_t` tokens, each after the first starting [`OVERLAP_TOKENS`] before
/// the one before ends (earlier if that would leave it shorter than `min_t`).
pub fn window_spans(t: usize, min_t: usize, max_t: usize) -> Vec<[usize; 2]> {
    if max_t <= OVERLAP_TOKENS {
        // No window could add a token: one span, which the window's length check refuses.
        return vec![[0, t]];
    }
    let mut spans = vec![[0, t.min(max_t)]];
    while let Some(&[_, prev]) = spans.last().filter(|s| s[1] < t) {
        let end = (prev - OVERLAP_TOKENS + max_t).min(t);
        spans.push([(prev - OVERLAP_TOKENS).min(end.saturating_sub(min_t)), end]);
    }
    spans
}

/// An inpainting as one job: a single window for a source the denoiser takes
/// whole, otherwise window after window; progress counts the steps of all.
pub struct InpaintJob {
    generate: GenerateRequest,
    /// The prompt's tokens (encoded once, for the heat map of windows copied whole).
    tokens: Tokens,
    /// The source latent `[1, T, 7, C]` and each token's kept share `[T · 7]`.
    source: Tensor<4>,
    mask: Vec<f32>,
    /// Extra passes of each step (`Keep::resample`).
    resample: usize,
    spans: Vec<[usize; 2]>,
    current: Option<InpaintWindow>,
    /// The joined result so far (tokens up to the last finished window's end).
    joined: Option<Latents>,
    finished: usize,
    done: usize,
    /// Set if a window could not start (every window is checked up front, so not expected).
    pub failed: Option<SaladError>,
}

impl InpaintJob {
    /// Where window `k`'s own tokens begin: the end of the window before it.
    fn own_start(&self, k: usize) -> usize {
        if k == 0 {
            0
        } else {
            self.spans[k - 1][1]
        }
    }

    /// Window `k`'s source and mask: the overlap with the joined result fully
    /// kept, then the source's own tokens with the caller's shares.
    fn window_source(&self, k: usize) -> (Tensor<4>, Vec<f32>) {
        let [a, b] = self.spans[k];
        let from = self.own_start(k);
        let own = self.source.clone().narrow(1, from, b - from);
        let mut mask = vec![1.0; (from - a) * 7];
        mask.extend_from_slice(&self.mask[from * 7..b * 7]);
        match &self.joined {
            Some(j) if from > a => (Tensor::cat(vec![j.z.clone().narrow(1, a, from - a), own], 1), mask),
            _ => (own, mask),
        }
    }

    fn start_window(&self, s: &Salad, k: usize) -> Result<Option<InpaintWindow>, SaladError> {
        let (source, mask) = self.window_source(k);
        if mask.iter().all(|&v| v >= 1.0) {
            return Ok(None);
        }
        let [a, b] = self.spans[k];
        let g = GenerateRequest {
            frames: 4 * (b - a),
            seed: self.generate.seed.wrapping_add(k as u64),
            ..self.generate.clone()
        };
        s.start_inpaint_window(source, mask, self.resample, &g).map(Some)
    }

    /// Append window `k`'s latents (its new tokens, and their rows of the heat map).
    fn join(&mut self, k: usize, l: Latents) {
        let [a, b] = self.spans[k];
        let from = self.own_start(k);
        let skip = from - a;
        self.joined = Some(match self.joined.take() {
            None => l,
            Some(j) => Latents {
                z: Tensor::cat(vec![j.z, l.z.narrow(1, skip, b - from)], 1),
                heat: Tensor::cat(vec![j.heat, l.heat.narrow(0, skip * 7, (b - from) * 7)], 0),
                tokens: j.tokens,
            },
        });
    }

    /// Window `k` holds only kept tokens: its stretch of the source as it is.
    fn copy(&mut self, k: usize) {
        let (z, _) = self.window_source(k);
        let rows = z.dims()[1] * 7;
        let heat = Tensor::zeros([rows, self.tokens.len()], &z.device());
        self.join(k, Latents { z, heat, tokens: self.tokens.clone() });
    }
}

impl InpaintJob {
    /// The running window, started if none runs; windows that hold only kept tokens
    /// are copied on the way (their steps counted done). `None` once all are finished
    /// or one could not start.
    fn ready(&mut self, s: &Salad) -> Option<&mut InpaintWindow> {
        while self.current.is_none() && self.failed.is_none() && self.finished < self.spans.len() {
            let k = self.finished;
            match self.start_window(s, k) {
                Ok(Some(j)) => self.current = Some(j),
                Ok(None) => {
                    self.copy(k);
                    self.done += passes(self.generate.steps, self.resample);
                    self.finished += 1;
                }
                Err(e) => self.failed = Some(e),
            }
        }
        self.current.as_mut()
    }

    /// After a step of the running window: count it, and join the window once it is done.
    fn stepped(&mut self) {
        self.done += 1;
        if let Some(j) = self.current.take_if(|j| j.done() == j.total()) {
            let l = j.latents().remove(0);
            self.join(self.finished, l);
            self.finished += 1;
        }
    }
}

impl Job for InpaintJob {
    fn step(&mut self, s: &Salad) {
        let Some(job) = self.ready(s) else { return };
        job.step(s);
        self.stepped();
    }

    fn done(&self) -> usize {
        if self.failed.is_some() {
            self.total()
        } else {
            self.done
        }
    }

    fn total(&self) -> usize {
        self.spans.len() * passes(self.generate.steps, self.resample)
    }

    /// The joined latents; none if a window failed.
    fn latents(self) -> Vec<Latents> {
        match (self.failed, self.joined) {
            (None, Some(l)) if self.finished == self.spans.len() => vec![l],
            _ => Vec::new(),
        }
    }
}

impl SplitStep for InpaintJob {
    fn pending(&mut self, s: &Salad) -> Option<(Tensor<4>, usize, Vec<usize>)> {
        self.ready(s)?.pending(s)
    }

    fn conditional_velocity(&mut self, s: &Salad) -> Option<Tensor<4>> {
        self.current.as_mut()?.conditional_velocity(s)
    }

    fn guided_update(&mut self, vc: Tensor<4>, vu: Tensor<4>) -> Result<(), SaladError> {
        let Some(job) = self.current.as_mut() else { return Ok(()) };
        job.guided_update(vc, vu)?;
        self.stepped();
        Ok(())
    }
}

impl Salad {
    /// A checked inpainting as a job. `source` is `[1, frames / 4, 7, C]` for
    /// `r.generate.frames` frames, from the shortest generation up to
    /// `Limits::max_long_frames`; past one window it runs window after window.
    pub fn start_inpaint(&self, source: Tensor<4>, r: &InpaintRequest) -> Result<InpaintJob, SaladError> {
        let g = &r.generate;
        let l = &self.limits;
        let (min_t, max_t, longest) = (l.min_frames / 4, l.max_frames / 4, l.max_long_frames.max(l.max_frames));
        if g.frames < l.min_frames || g.frames > longest {
            return Err(SaladError::Argument(format!(
                "an inpainting's source takes {} to {longest} frames ({:.1} to {:.1} s), got {} frames",
                l.min_frames,
                l.min_frames as f64 / 20.0,
                longest as f64 / 20.0,
                g.frames
            )));
        }
        // Steps, guidance and the multiple of 4 here; the window lengths are the windows'.
        self.check(&GenerateRequest { frames: g.frames.min(l.max_frames), ..g.clone() })?;
        if !g.frames.is_multiple_of(4) {
            return Err(SaladError::Argument(format!("the length must be a multiple of 4 frames, got {}", g.frames)));
        }
        // A window copied whole never encodes the prompt: it is checked here.
        let tokens = self.text.tokenizer().encode(&g.prompt)?;
        let t = self.source_tokens(&source, g.frames)?;
        let mask = r.keep.mask(g.frames)?;
        let spans = window_spans(t, min_t, max_t);
        let mut job = InpaintJob {
            generate: g.clone(),
            tokens,
            source,
            mask,
            resample: r.keep.resample,
            spans,
            current: None,
            joined: None,
            finished: 0,
            done: 0,
            failed: None,
        };
        // The first window starts now, so a bad request fails here, not at the first step.
        job.current = job.start_window(self, 0)?;
        Ok(job)
    }

    /// Inpaint a source latent (from [`Salad::encode`] or a generation's [`Latents`]).
    pub fn inpaint(
        &self,
        source: Tensor<4>,
        r: &InpaintRequest,
        progress: &mut dyn Progress,
    ) -> Result<Motion, SaladError> {
        let l = self.run(self.start_inpaint(source, r)?, progress)?;
        let l =
            l.into_iter().next().ok_or_else(|| SaladError::Argument("an inpainting window could not start".into()))?;
        self.finish(l)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn long_sources_split_into_overlapping_windows() {
        assert_eq!(window_spans(100, 10, 10), vec![[0, 100]], "windows too short to overlap: no loop");
        assert_eq!(window_spans(49, 10, 49), vec![[0, 49]]);
        assert_eq!(window_spans(12, 10, 49), vec![[0, 12]]);
        // 30 s: 150 tokens, windows of 39 new tokens after the first.
        let w = window_spans(150, 10, 49);
        assert_eq!(w, vec![[0, 49], [39, 88], [78, 127], [117, 150]]);
        // A short tail window starts early enough to be min_t long.
        assert_eq!(window_spans(50, 12, 49), vec![[0, 49], [38, 50]]);
        for t in 1..400 {
            let w = window_spans(t, 10, 49);
            assert_eq!(w.last().unwrap()[1], t);
            assert!(w.iter().all(|&[a, b]| b - a <= 49 && (b - a >= 10 || t < 10)), "{t}: {w:?}");
            assert!(w.windows(2).all(|p| p[1][0] + OVERLAP_TOKENS <= p[0][1] && p[1][1] > p[0][1]), "{t}: {w:?}");
        }
    }
}
