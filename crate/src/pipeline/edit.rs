//! Editing: the source and the edited generation in lockstep (SALAD's
//! Algorithm 1), the edit applied by the attention controller.

use super::request::{Edit, EditRequest, Motion};
use super::{initial_noise, Progress, Salad, SaladError};
use crate::diffusion::Ddim;
use crate::editing::{align_tokens, CrossEdit, EditController, MirrorMode};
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

/// Index of a word of the prompt, matched case-insensitively.
fn find_word(tokens: &Tokens, word: &str) -> Result<usize, SaladError> {
    let want = word.trim().to_lowercase();
    tokens.words.iter().position(|w| w.to_lowercase() == want).ok_or_else(|| {
        SaladError::Argument(format!("the word {word:?} is not in the prompt; its words are: {}", tokens.words.join(", ")))
    })
}

impl Salad {
    /// The cross-attention edit and the edited prompt's tokens.
    pub(crate) fn plan(&self, src: &Tokens, edit: &Edit) -> Result<(CrossEdit, Tokens), SaladError> {
        let tok = self.text.tokenizer();
        Ok(match edit {
            Edit::WordSwap { target, source_fraction } => {
                if !(0.0..=1.0).contains(source_fraction) {
                    return Err(SaladError::Argument(format!("the swap fraction must be in [0, 1], got {source_fraction}")));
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
                    return Err(SaladError::Argument(format!("the re-weighting scale must be between -3 and 3, got {scale}")));
                }
                let w = find_word(src, word)?;
                (CrossEdit::Reweight { tokens: src.tokens_of_word(w), scale: *scale }, src.clone())
            }
            Edit::Mirror { mode } => (CrossEdit::Mirror { mode: MirrorMode::parse(mode).map_err(SaladError::Argument)? }, src.clone()),
        })
    }

    /// The source motion and its edit, from the same noise.
    pub fn edit(&self, r: &EditRequest, progress: &mut dyn Progress) -> Result<(Motion, Motion), SaladError> {
        let g = &r.source;
        self.check(g)?;
        if !(0.0..=1.0).contains(&r.self_attn_fraction) {
            return Err(SaladError::Argument(format!("the self-attention fraction must be in [0, 1], got {}", r.self_attn_fraction)));
        }
        let src = self.text.tokenizer().encode(&g.prompt)?;
        let (cross, tgt) = self.plan(&src, &r.edit)?;
        let t = g.frames / 4;
        let ddim = Ddim::new(self.schedule.clone(), g.steps).map_err(SaladError::Argument)?;
        let uncond = self.text.tokenizer().unconditional();
        let cond = self.conditioning(vec![uncond.clone(), src.clone(), uncond, tgt.clone()], t)?;
        let noise = initial_noise(g.seed, t, self.vae.config.latent_dim, &self.device());
        let (mut zs, mut ze) = (noise.clone(), noise);
        let mut ctrl = EditController::new(cross, r.self_attn_fraction, g.steps);
        let guide = |v: Tensor<4>, u: Tensor<4>| u.clone() + (v - u) * g.guidance;
        for (i, &step) in ddim.timesteps.iter().enumerate() {
            ctrl.step = i;
            let x = Tensor::cat(vec![zs.clone(), zs.clone(), ze.clone(), ze.clone()], 0);
            let v = self.denoiser.forward(x, &[step; 4], &cond, &mut ctrl);
            let mut b = v.chunk(4, 0).into_iter();
            let (su, sc, eu, ec) = (b.next().unwrap(), b.next().unwrap(), b.next().unwrap(), b.next().unwrap());
            zs = ddim.step(guide(sc, su), step, zs);
            ze = ddim.step(guide(ec, eu), step, ze);
            if !progress.step(i + 1, g.steps) {
                return Err(SaladError::Cancelled);
            }
        }
        let n = ctrl.heat_count.max(1) as f64;
        let [hs, he] = ctrl.heat;
        let zero = || Tensor::zeros([t * 7, 1], &self.device());
        let source = self.finish(zs, hs.map(|h| h / n).unwrap_or_else(zero), &src)?;
        let edited = self.finish(ze, he.map(|h| h / n).unwrap_or_else(zero), &tgt)?;
        Ok((source, edited))
    }
}
