//! Editing: the source and the edited generation in lockstep (SALAD's
//! Algorithm 1), the edit applied by the attention controller.

use super::request::{Edit, EditRequest, Motion};
use super::sample::{guide, mean_heat};
use super::{initial_noise, Job, Latents, Progress, Salad, SaladError};
use crate::denoiser::Conditioning;
use crate::diffusion::Ddim;
use crate::editing::{align_tokens, CrossEdit, EditController, MirrorMode};
use crate::motion::Features;
use crate::text::Tokens;
use burn::tensor::Tensor;

/// For word swap: every target token's source tokens and weights. Words are
/// matched by position; a word split into a different number of pieces
/// shares its source word's attention evenly (Prompt-to-Prompt's mapper).
pub fn word_swap_columns(src: &Tokens, tgt: &Tokens) -> Result<Vec<Vec<(usize, f32)>>, SaladError> {
    if src.words.len() != tgt.words.len() {
        return Err(SaladError::Argument(format!(
            "word swap needs prompts with the same number of words ({} and {}); use refinement to add words",
            src.words.len(),
            tgt.words.len()
        )));
    }
    Ok((0..tgt.len())
        .map(|j| match tgt.word_ids[j] {
            // [CLS] and [SEP] map to their counterparts.
            None => vec![(if j == 0 { 0 } else { src.len() - 1 }, 1.0)],
            Some(w) => {
                let s = src.tokens_of_word(w as usize);
                let n_t = tgt.tokens_of_word(w as usize).len();
                if s.len() == n_t {
                    let k = tgt.tokens_of_word(w as usize).iter().position(|&t| t == j).unwrap_or(0);
                    vec![(s[k], 1.0)]
                } else {
                    s.iter().map(|&i| (i, 1.0 / n_t as f32)).collect()
                }
            }
        })
        .collect())
}

/// Every token of every occurrence of a word of the prompt, matched case-insensitively
/// (Prompt-to-Prompt's `get_word_inds` for a word given as text: all its pieces, everywhere).
pub fn word_tokens(tokens: &Tokens, word: &str) -> Result<Vec<usize>, SaladError> {
    let want = word.trim().to_lowercase();
    let out: Vec<usize> = (0..tokens.words.len())
        .filter(|&w| tokens.words[w].to_lowercase() == want)
        .flat_map(|w| tokens.tokens_of_word(w))
        .collect();
    if out.is_empty() {
        return Err(SaladError::Argument(format!(
            "the word {word:?} is not in the prompt; its words are: {}",
            tokens.words.join(", ")
        )));
    }
    Ok(out)
}

impl Salad {
    /// The cross-attention edit and the edited prompt's tokens.
    pub(crate) fn plan(&self, src: &Tokens, edit: &Edit) -> Result<(CrossEdit, Tokens), SaladError> {
        let tok = self.text.tokenizer();
        Ok(match edit {
            Edit::WordSwap { target, source_fraction } => {
                if !(0.0..=1.0).contains(source_fraction) {
                    return Err(SaladError::Argument(format!(
                        "the swap fraction must be in [0, 1], got {source_fraction}"
                    )));
                }
                let tgt = tok.encode(target)?;
                (CrossEdit::WordSwap { fraction: *source_fraction, columns: word_swap_columns(src, &tgt)? }, tgt)
            }
            Edit::Refine { target } => {
                let tgt = tok.encode(target)?;
                (CrossEdit::Refine { map: align_tokens(&src.ids, &tgt.ids) }, tgt)
            }
            Edit::Reweight { word, scale } => {
                if !scale.is_finite() || scale.abs() > 3.0 {
                    return Err(SaladError::Argument(format!(
                        "the re-weighting scale must be between -3 and 3, got {scale}"
                    )));
                }
                (CrossEdit::Reweight { tokens: word_tokens(src, word)?, scale: *scale }, src.clone())
            }
            Edit::Mirror { mode } => (
                CrossEdit::Mirror { mode: MirrorMode::parse(mode).map_err(|e| SaladError::Argument(e.to_string()))? },
                src.clone(),
            ),
        })
    }

    /// A checked edit request as a job: both prompts encoded, one noise.
    pub fn start_edit(&self, r: &EditRequest) -> Result<EditJob, SaladError> {
        let g = &r.source;
        let noise = initial_noise(g.seed, g.frames / 4, self.vae.config.latent_dim, &self.device());
        self.start_edit_from(r, noise)
    }

    /// [`Salad::start_edit`] from a given noise `[1, frames / 4, 7, C]` instead
    /// of the seed's: the inverted noise of a real motion ([`Salad::invert`]),
    /// whose source branch then regenerates that motion.
    pub fn start_edit_from(&self, r: &EditRequest, noise: Tensor<4>) -> Result<EditJob, SaladError> {
        let g = &r.source;
        let want = [1, g.frames / 4, 7, self.vae.config.latent_dim];
        if noise.dims() != want {
            return Err(SaladError::Argument(format!(
                "the edit's noise is {:?}, its request needs {want:?}",
                noise.dims()
            )));
        }
        self.check(g)?;
        if !(0.0..=1.0).contains(&r.self_attn_fraction) {
            return Err(SaladError::Argument(format!(
                "the self-attention fraction must be in [0, 1], got {}",
                r.self_attn_fraction
            )));
        }
        let src = self.text.tokenizer().encode(&g.prompt)?;
        let (cross, tgt) = self.plan(&src, &r.edit)?;
        let t = g.frames / 4;
        let ddim = Ddim::new(self.schedule.clone(), g.steps).map_err(|e| SaladError::Argument(e.to_string()))?;
        let ctrl = EditController::new(cross, r.self_attn_fraction, g.steps, t);
        let n = ctrl.generations();
        let uncond = self.text.tokenizer().unconditional();
        let mut prompts = vec![uncond; n];
        prompts.extend([src.clone(), tgt.clone(), tgt.clone()].into_iter().take(n));
        let cond = self.conditioning(prompts, vec![t; 2 * n])?;
        Ok(EditJob { ddim, cond, guidance: g.guidance, zs: noise.clone(), ze: noise, ctrl, src, tgt, next: 0 })
    }

    /// The exact left-right mirror of a motion (x reflected, left and right
    /// swapped; [`crate::motion::mirror`]), its attention maps with the parts
    /// swapped too: the geometric counterpart of attention mirroring.
    pub fn reflect(&self, m: &Motion) -> Result<Motion, SaladError> {
        let dim = self.normalizer.dim();
        if m.features.is_empty() || !m.features.len().is_multiple_of(dim) {
            return Err(SaladError::Argument(format!(
                "a motion of {} feature values is not frames x {dim}",
                m.features.len()
            )));
        }
        let f = crate::motion::mirror::mirror_features(&crate::HUMANML3D, &Features { dim, data: m.features.clone() });
        let joints = crate::motion::recover_from_ric(&f, 22).iter().flatten().flatten().map(|&v| v as f32).collect();
        let mut attention = m.attention.clone();
        let per_part = attention.frames * attention.words.len();
        if attention.data.len() == 7 * per_part {
            for (p, q) in crate::skeleton::topology::BODY_PART_MIRROR.iter().enumerate() {
                attention.data[p * per_part..(p + 1) * per_part]
                    .copy_from_slice(&m.attention.data[q * per_part..(q + 1) * per_part]);
            }
        }
        Ok(Motion { fps: m.fps, frames: f.frames(), joints, features: f.data, attention })
    }

    /// The source motion and its edit, from the same noise.
    pub fn edit(&self, r: &EditRequest, progress: &mut dyn Progress) -> Result<(Motion, Motion), SaladError> {
        let job = self.start_edit(r)?;
        let mut out = self.run(job, progress)?.into_iter();
        let (source, edited) = (out.next().expect("source"), out.next().expect("edit"));
        Ok((self.finish(source)?, self.finish(edited)?))
    }
}

/// The source and the edited generation in lockstep, one batch
/// `[source uncond, edit uncond, source cond, edit cond]` a step: the
/// controller sees each source map while the same edited map is formed.
/// An edit that reads M* adds a free branch (the edited latent again, under
/// the target prompt, nothing injected) to each half; its prediction is not
/// used. The unconditional half is left alone, so natively it runs beside
/// the conditional one (`Denoiser::forward`).
pub struct EditJob {
    ddim: Ddim,
    cond: Conditioning,
    guidance: f64,
    zs: Tensor<4>,
    ze: Tensor<4>,
    ctrl: EditController,
    src: Tokens,
    tgt: Tokens,
    next: usize,
}

impl Job for EditJob {
    fn step(&mut self, s: &Salad) {
        let i = self.next;
        self.ctrl.step = i;
        let Some(&step) = self.ddim.timesteps.get(i) else { return };
        let n = self.ctrl.generations();
        let half = [self.zs.clone(), self.ze.clone(), self.ze.clone()];
        let x = Tensor::cat(half.iter().take(n).chain(half.iter().take(n)).cloned().collect(), 0);
        let v = s.denoiser.forward(x, &vec![step; 2 * n], &self.cond, &mut self.ctrl);
        let b = v.chunk(2 * n, 0);
        let (su, eu, sc, ec) = (b[0].clone(), b[1].clone(), b[n].clone(), b[n + 1].clone());
        self.zs = self.ddim.step(guide(sc, su, self.guidance), step, self.zs.clone());
        self.ze = self.ddim.step(guide(ec, eu, self.guidance), step, self.ze.clone());
        self.next += 1;
    }

    fn done(&self) -> usize {
        self.next
    }

    fn total(&self) -> usize {
        self.ddim.timesteps.len()
    }

    fn latents(self) -> Vec<Latents> {
        let rows = self.zs.dims()[1] * 7;
        let dev = self.zs.device();
        let n = self.ctrl.heat_count;
        let [hs, he] = self.ctrl.heat;
        vec![
            Latents { z: self.zs, heat: mean_heat(hs, n, rows, self.src.len(), &dev), tokens: self.src },
            Latents { z: self.ze, heat: mean_heat(he, n, rows, self.tgt.len(), &dev), tokens: self.tgt },
        ]
    }
}
