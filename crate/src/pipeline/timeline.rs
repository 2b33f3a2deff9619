//! Motions longer than one window, from a timeline of prompts: the denoiser
//! sees at most `Limits::max_frames` (9.8 s), so a long motion is made of
//! windows, each continuing the last. A window keeps the previous one's last
//! two seconds of latent tokens and inpaints the rest under its segment's
//! prompt ([`super::inpaint`]). The last [`SEAM_TOKENS`] of those are kept
//! only in part (a ramp from kept to regenerated) and taken from the new
//! window, so the change of prompt is eased in over them; the windows'
//! latents join into one sequence, which the VAE decodes at once (its decoder
//! is convolutional in time).

use super::inpaint::{InpaintWindow, Keep};
use super::request::{GenerateRequest, Limits, Motion};
use super::sample::{GenerateJob, Job, Latents, SplitStep};
use super::{Progress, Salad, SaladError};
use crate::text::Tokens;
use burn::tensor::Tensor;
use serde::{Deserialize, Serialize};

/// Latent tokens a window keeps from the one before (4 frames each: 2 s).
pub const OVERLAP_TOKENS: usize = 10;
/// Of those, the last ones blended into the new window (1.2 s). On the shipped
/// weights (a 30 s timeline of five prompts, seeds 0-2) the jerk at the
/// transitions fell 11 of 12 times against a fully kept overlap (mean 187 →
/// 162 m/s³; docs/editing.md).
pub const SEAM_TOKENS: usize = 6;

/// One prompt over `[start, end)` seconds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Segment {
    pub prompt: String,
    pub start: f64,
    pub end: f64,
}

/// Segments back to back from 0 s, with the sampling of every window.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TimelineRequest {
    pub segments: Vec<Segment>,
    #[serde(default = "default_steps")]
    pub steps: usize,
    #[serde(default = "default_guidance")]
    pub guidance: f64,
    #[serde(default)]
    pub seed: u64,
}

fn default_steps() -> usize {
    50
}

fn default_guidance() -> f64 {
    super::DEFAULT_GUIDANCE
}

/// One window: its prompt, latent tokens, and how many of them are new.
#[derive(Debug, Clone, PartialEq)]
pub struct Window {
    pub prompt: String,
    pub tokens: usize,
    pub new: usize,
}

impl TimelineRequest {
    /// The windows, checked: segments from 0 s, back to back, each at least
    /// 0.4 s (the first at least the shortest generation), at most
    /// `limits.max_long_frames` in all.
    pub fn windows(&self, limits: &Limits) -> Result<Vec<Window>, SaladError> {
        let bad = |m: String| Err(SaladError::Argument(m));
        if self.segments.is_empty() {
            return bad("a timeline needs at least one segment".into());
        }
        let (min_t, max_t) = (limits.min_frames / 4, limits.max_frames / 4);
        let mut at = 0.0;
        let mut windows: Vec<Window> = Vec::new();
        for (i, seg) in self.segments.iter().enumerate() {
            if !(seg.start.is_finite() && seg.end.is_finite()) || (seg.start - at).abs() > 0.05 || seg.end <= seg.start
            {
                return bad(format!(
                    "segment {} ({:?}, {}-{} s) must start where the one before ends ({at} s) and end after it starts",
                    i + 1,
                    seg.prompt,
                    seg.start,
                    seg.end
                ));
            }
            let longest = limits.max_long_frames as f64 / 20.0;
            if seg.end > longest {
                return bad(format!("a timeline is at most {longest} s long, this one reaches {} s", seg.end));
            }
            at = seg.end;
            // Tokens are 0.2 s; a segment takes the tokens between its rounded ends.
            let mut left = (seg.end * 5.0).round() as usize - (seg.start * 5.0).round() as usize;
            if left < 2 || (i == 0 && left < min_t) {
                let need = if i == 0 { min_t as f64 * 0.2 } else { 0.4 };
                return bad(format!(
                    "segment {} ({:?}) is {:.1} s; it needs at least {need:.1} s",
                    i + 1,
                    seg.prompt,
                    seg.end - seg.start
                ));
            }
            while left > 0 {
                let w = match windows.is_empty() {
                    true => Window { prompt: seg.prompt.clone(), tokens: left.min(max_t), new: left.min(max_t) },
                    false => {
                        let new = left.min(max_t - OVERLAP_TOKENS);
                        Window { prompt: seg.prompt.clone(), tokens: OVERLAP_TOKENS + new, new }
                    }
                };
                left -= w.new;
                windows.push(w);
            }
        }
        Ok(windows)
    }
}

/// The job of a window: the first generates, the others inpaint.
enum WindowJob {
    First(Box<GenerateJob>),
    Next(Box<InpaintWindow>),
}

impl WindowJob {
    fn split(&mut self) -> &mut dyn SplitStep {
        match self {
            WindowJob::First(j) => j.as_mut(),
            WindowJob::Next(j) => j.as_mut(),
        }
    }

    fn finished(&self) -> bool {
        match self {
            WindowJob::First(j) => j.done() == j.total(),
            WindowJob::Next(j) => j.done() == j.total(),
        }
    }

    fn latent(self) -> Tensor<4> {
        match self {
            WindowJob::First(j) => j.latents().remove(0).z,
            WindowJob::Next(j) => j.latents().remove(0).z,
        }
    }
}

/// A whole timeline as one job: window after window, each started from the
/// latent the one before left; progress counts the steps of all windows.
pub struct TimelineJob {
    windows: Vec<Window>,
    steps: usize,
    guidance: f64,
    seed: u64,
    /// The running window (index, job), and the joined latents of those finished.
    current: Option<(usize, WindowJob)>,
    joined: Option<Tensor<4>>,
    finished: usize,
    done: usize,
    /// Set if a window could not start (the windows are checked up front, so not expected).
    pub failed: Option<SaladError>,
    tokens: Tokens,
}

impl TimelineJob {
    fn start_window(&self, s: &Salad, k: usize) -> Result<WindowJob, SaladError> {
        let w = &self.windows[k];
        let g = GenerateRequest {
            prompt: w.prompt.clone(),
            frames: 4 * w.tokens,
            steps: self.steps,
            guidance: self.guidance,
            seed: self.seed.wrapping_add(k as u64),
        };
        Ok(match &self.joined {
            None => WindowJob::First(Box::new(s.start_generate(&g)?)),
            Some(prev) => {
                let [_, t, parts, c] = prev.dims();
                let tail = prev.clone().narrow(1, t - OVERLAP_TOKENS, OVERLAP_TOKENS);
                let source = Tensor::cat(vec![tail, Tensor::zeros([1, w.new, parts, c], &prev.device())], 1);
                let keep = Keep { frames: vec![[0, 4 * OVERLAP_TOKENS]], blend: SEAM_TOKENS, ..Keep::default() };
                WindowJob::Next(Box::new(s.start_inpaint_window(source, keep.mask(g.frames)?, keep.resample, &g)?))
            }
        })
    }
}

impl TimelineJob {
    /// The running window, started if none runs; `None` once all are finished or one
    /// could not start.
    fn ready(&mut self, s: &Salad) -> Option<&mut WindowJob> {
        if self.current.is_none() && self.failed.is_none() && self.finished < self.windows.len() {
            match self.start_window(s, self.finished) {
                Ok(j) => self.current = Some((self.finished, j)),
                Err(e) => self.failed = Some(e),
            }
        }
        self.current.as_mut().map(|(_, j)| j)
    }

    /// After a step of the running window: count it, and join the window once it is done.
    fn stepped(&mut self) {
        self.done += 1;
        let Some((k, job)) = self.current.take_if(|(_, j)| j.finished()) else { return };
        let z = job.latent();
        let new = self.windows[k].new;
        // The tokens before the seam come out as kept; from the seam on, the new window's.
        self.joined = Some(match self.joined.take() {
            None => z,
            Some(j) => {
                let keep = j.dims()[1] - SEAM_TOKENS;
                Tensor::cat(vec![j.narrow(1, 0, keep), z.narrow(1, OVERLAP_TOKENS - SEAM_TOKENS, SEAM_TOKENS + new)], 1)
            }
        });
        self.finished += 1;
    }
}

impl Job for TimelineJob {
    fn step(&mut self, s: &Salad) {
        let Some(job) = self.ready(s) else { return };
        job.split().step(s);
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
        self.windows.len() * self.steps
    }

    /// The joined latents; none if a window failed.
    fn latents(self) -> Vec<Latents> {
        let z = match (self.failed, self.joined) {
            (None, Some(z)) if self.finished == self.windows.len() => z,
            _ => return Vec::new(),
        };
        let rows = z.dims()[1] * 7;
        let heat = Tensor::zeros([rows, self.tokens.len()], &z.device());
        vec![Latents { z, heat, tokens: self.tokens }]
    }
}

impl SplitStep for TimelineJob {
    fn pending(&mut self, s: &Salad) -> Option<(Tensor<4>, usize, Vec<usize>)> {
        self.ready(s)?.split().pending(s)
    }

    fn conditional_velocity(&mut self, s: &Salad) -> Option<Tensor<4>> {
        self.current.as_mut()?.1.split().conditional_velocity(s)
    }

    fn guided_update(&mut self, vc: Tensor<4>, vu: Tensor<4>) -> Result<(), SaladError> {
        let Some((_, job)) = self.current.as_mut() else { return Ok(()) };
        job.split().guided_update(vc, vu)?;
        self.stepped();
        Ok(())
    }
}

impl Salad {
    /// A checked timeline as one job.
    pub fn start_timeline(&self, r: &TimelineRequest) -> Result<TimelineJob, SaladError> {
        let windows = self.windows_checked(r)?;
        Ok(TimelineJob {
            windows,
            steps: r.steps,
            guidance: r.guidance,
            seed: r.seed,
            current: None,
            joined: None,
            finished: 0,
            done: 0,
            failed: None,
            tokens: self.text.tokenizer().unconditional(),
        })
    }

    /// A long motion from a timeline: window after window, each continuing
    /// the last. `progress` sees the steps of all windows together.
    pub fn generate_timeline(&self, r: &TimelineRequest, progress: &mut dyn Progress) -> Result<Motion, SaladError> {
        let l = self.run(self.start_timeline(r)?, progress)?;
        let l = l.into_iter().next().ok_or_else(|| SaladError::Argument("a timeline window could not start".into()))?;
        self.finish(l)
    }

    /// The windows of a timeline whose sampling settings are valid.
    fn windows_checked(&self, r: &TimelineRequest) -> Result<Vec<Window>, SaladError> {
        let windows = r.windows(&self.limits)?;
        self.check(&GenerateRequest {
            prompt: String::new(),
            frames: self.limits.min_frames,
            steps: r.steps,
            guidance: r.guidance,
            seed: r.seed,
        })?;
        for w in &windows {
            self.text.tokenizer().encode(&w.prompt)?;
        }
        Ok(windows)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn timeline(segments: &[(&str, f64, f64)]) -> TimelineRequest {
        TimelineRequest {
            segments: segments.iter().map(|&(p, start, end)| Segment { prompt: p.into(), start, end }).collect(),
            steps: 10,
            guidance: 5.5,
            seed: 0,
        }
    }

    #[test]
    fn timelines_split_into_overlapping_windows() {
        let l = Limits::default();
        let w = timeline(&[("walk forward", 0.0, 6.0), ("turn left", 6.0, 9.0), ("sit down", 9.0, 14.0)])
            .windows(&l)
            .unwrap();
        let shape: Vec<(usize, usize)> = w.iter().map(|w| (w.tokens, w.new)).collect();
        assert_eq!(shape, vec![(30, 30), (25, 15), (35, 25)]);
        assert_eq!(w.iter().map(|w| w.new).sum::<usize>(), 70, "14 s is 70 tokens");
        // 30 s of one prompt: 49 tokens, then windows of 39 new.
        let w = timeline(&[("walk", 0.0, 30.0)]).windows(&l).unwrap();
        assert_eq!(w.iter().map(|w| w.new).collect::<Vec<_>>(), vec![49, 39, 39, 23]);
        assert!(w.iter().all(|w| w.tokens <= 49));
        let err = |s: &[(&str, f64, f64)]| timeline(s).windows(&l).unwrap_err().to_string();
        assert!(err(&[]).contains("at least one segment"));
        assert!(err(&[("walk", 0.0, 600.0)]).contains("at most 120"));
        assert!(err(&[("walk", 0.0, 6.0), ("run", 7.0, 9.0)]).contains("segment 2"));
        assert!(err(&[("walk", 0.0, 1.0)]).contains("at least 2.0 s"));
        assert!(err(&[("walk", 0.0, 4.0), ("stop", 4.0, 4.2)]).contains("at least 0.4 s"));
        assert!(err(&[("walk", 0.0, f64::NAN)]).contains("segment 1"));
    }
}
