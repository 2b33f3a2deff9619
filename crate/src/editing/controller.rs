//! The attention controller of zero-shot editing (SALAD's Algorithm 1, in
//! the manner of Prompt-to-Prompt). The source and the edited generation
//! run in lockstep in one batch, `[source uncond, edit uncond, source cond,
//! edit cond]`, so every map of the source is at hand when the same map of
//! the edit is computed: nothing is stored across steps or layers.
//! Only the edited conditional branch is changed; it keeps its own values V.
//! Where an edit needs the target's own maps M* (refinement's new tokens, a
//! word swap after τ while self-attention is still injected), a third, free
//! branch runs beside: the edited latent under the target prompt with nothing
//! injected, as the official `edit()` takes M* from a separate guided pass.
//! The controller watches the conditional half alone, so it sees either the
//! whole batch or `[source cond, edit cond(, free cond)]`: the last blocks.

use crate::denoiser::{AttentionController, AttnKind, AttnSite, Watched};
use crate::skeleton::topology::BODY_PART_MIRROR;
use burn::tensor::{Int, Tensor, TensorData};

/// Which counterpart body parts mirroring swaps.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MirrorMode {
    /// Left and right leg.
    Lower,
    /// Left and right arm.
    Upper,
    All,
}

/// A mirror mode name other than lower, upper or all.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("mirror mode must be lower, upper or all, got {0:?}")]
pub struct MirrorModeError(pub String);

impl MirrorMode {
    pub fn parse(s: &str) -> Result<Self, MirrorModeError> {
        match s {
            "lower" => Ok(MirrorMode::Lower),
            "upper" => Ok(MirrorMode::Upper),
            "all" => Ok(MirrorMode::All),
            _ => Err(MirrorModeError(s.to_string())),
        }
    }

    /// Body-part permutation: part p takes the map of part perm[p].
    pub fn permutation(&self) -> [usize; 7] {
        let mut p = [0, 1, 2, 3, 4, 5, 6];
        for (j, m) in BODY_PART_MIRROR.iter().enumerate() {
            let legs = j == 1 || j == 2;
            let arms = j == 4 || j == 5;
            if (legs && *self != MirrorMode::Upper) || (arms && *self != MirrorMode::Lower) {
                p[j] = *m;
            }
        }
        p
    }
}

/// How the edited branch's cross-attention is formed from the source's.
#[derive(Debug, Clone)]
pub enum CrossEdit {
    /// Source maps for the first `fraction` of the steps (τ = (1 − fraction)·T),
    /// carried to the target's tokens by `columns[j]` = (source token, weight)
    /// pairs; a swapped word of n pieces shares its source word's attention.
    WordSwap {
        fraction: f64,
        columns: Vec<Vec<(usize, f32)>>,
    },
    /// `map[j]`: the source token of edited token j, None for a new token.
    Refine {
        map: Vec<Option<usize>>,
    },
    /// Columns of the chosen tokens scaled by `scale`, no renormalisation.
    Reweight {
        tokens: Vec<usize>,
        scale: f64,
    },
    Mirror {
        mode: MirrorMode,
    },
}

impl CrossEdit {
    /// Whether the edit reads M*, the target's maps with nothing injected, at a
    /// step where the edited branch's own maps are not that: refinement's new
    /// tokens at every step; a word swap after τ while the source's
    /// self-attention is still injected. The other edits read only the source.
    pub fn needs_free_branch(&self, self_attn_fraction: f64) -> bool {
        match self {
            CrossEdit::Refine { .. } => true,
            CrossEdit::WordSwap { fraction, .. } => self_attn_fraction > *fraction,
            CrossEdit::Reweight { .. } | CrossEdit::Mirror { .. } => false,
        }
    }
}

pub struct EditController {
    pub cross: CrossEdit,
    /// Source self-attention maps are injected for this fraction of the steps.
    pub self_attn_fraction: f64,
    /// Current step and step count (set by the sampler before each step).
    pub step: usize,
    pub steps: usize,
    /// Latent frames T of the generations (the rows of a skeletal map).
    pub frames: usize,
    /// A free branch (M*) follows the edited one in each half of the batch.
    pub free: bool,
    /// Running sum of cross maps (averaged over heads) of source and edit, [T·7, L] each.
    pub heat: [Option<Tensor<2>>; 2],
    pub heat_count: usize,
}

impl EditController {
    pub fn new(cross: CrossEdit, self_attn_fraction: f64, steps: usize, frames: usize) -> Self {
        let free = cross.needs_free_branch(self_attn_fraction);
        EditController { cross, self_attn_fraction, step: 0, steps, frames, free, heat: [None, None], heat_count: 0 }
    }

    /// Generations in each half of the lockstep batch: source, edit and the free branch if any.
    pub fn generations(&self) -> usize {
        2 + self.free as usize
    }

    fn fraction(&self) -> f64 {
        self.step as f64 / self.steps.max(1) as f64
    }

    /// The edited conditional block of a cross map from the source's and M*
    /// (the free branch's, or the edited branch's own where they are the same).
    pub fn edit_cross(&self, src: Tensor<4>, own: Tensor<4>) -> Tensor<4> {
        let device = src.device();
        match &self.cross {
            CrossEdit::WordSwap { fraction, columns } => {
                if self.fraction() >= *fraction {
                    return own;
                }
                let l = src.dims()[3];
                let mut m = vec![0f32; l * l];
                for (j, col) in columns.iter().enumerate().take(l) {
                    for &(i, w) in col {
                        if i < l {
                            m[i * l + j] += w;
                        }
                    }
                }
                src.matmul(Tensor::<2>::from_data(TensorData::new(m, [l, l]), &device).unsqueeze::<4>())
            }
            CrossEdit::Refine { map } => {
                let l = src.dims()[3];
                let idx: Vec<i64> = (0..l).map(|j| map.get(j).copied().flatten().unwrap_or(0) as i64).collect();
                let keep: Vec<f32> =
                    (0..l).map(|j| if map.get(j).copied().flatten().is_some() { 1.0 } else { 0.0 }).collect();
                let idx = Tensor::<1, Int>::from_data(TensorData::new(idx, [l]), &device);
                let keep = Tensor::<1>::from_data(TensorData::new(keep, [l]), &device).reshape([1, 1, 1, l]);
                src.select(3, idx) * keep.clone() + own * (keep.neg() + 1.0)
            }
            CrossEdit::Reweight { tokens, scale } => {
                let l = src.dims()[3];
                let w: Vec<f32> = (0..l).map(|j| if tokens.contains(&j) { *scale as f32 } else { 1.0 }).collect();
                src * Tensor::<1>::from_data(TensorData::new(w, [l]), &device).reshape([1, 1, 1, l])
            }
            CrossEdit::Mirror { mode } => mirror_rows(src, *mode),
        }
    }
}

/// A generation's self-attention maps as its mirror's: temporal maps
/// `[7, H, T, T]` (one per part) taken from the counterpart part, skeletal
/// maps `[T, H, 7, 7]` with parts permuted in rows and columns.
pub fn mirror_self(w: Tensor<4>, kind: AttnKind, mode: MirrorMode) -> Tensor<4> {
    let perm: Vec<i64> = mode.permutation().iter().map(|&p| p as i64).collect();
    let idx = Tensor::<1, Int>::from_data(TensorData::new(perm, [7]), &w.device());
    match kind {
        AttnKind::Temporal => w.select(0, idx),
        AttnKind::Skeletal => w.select(2, idx.clone()).select(3, idx),
        AttnKind::Cross => w,
    }
}

/// Swap the rows (latent tokens t·7 + j) of counterpart body parts in a cross map [N, H, T·7, L].
pub fn mirror_rows(w: Tensor<4>, mode: MirrorMode) -> Tensor<4> {
    let rows = w.dims()[2];
    let perm = mode.permutation();
    let idx: Vec<i64> = (0..rows).map(|r| (r / 7 * 7 + perm[r % 7]) as i64).collect();
    let idx = Tensor::<1, Int>::from_data(TensorData::new(idx, [rows]), &w.device());
    w.select(2, idx)
}

/// Split a lockstep map along the batch into its blocks: 2n for the whole
/// batch of n generations, n for its conditional half; the conditional
/// source, edit and free blocks are the last n.
fn blocks(w: Tensor<4>, rows_per_block: usize) -> Vec<Tensor<4>> {
    let n = w.dims()[0] / rows_per_block.max(1);
    w.chunk(n.max(1), 0)
}

impl AttentionController for EditController {
    fn attention(&mut self, site: AttnSite, w: Tensor<4>) -> Tensor<4> {
        // Rows of one generation: 7 body parts (temporal), T frames (skeletal), 1 (cross).
        let rows = match site.kind {
            AttnKind::Temporal => 7,
            AttnKind::Skeletal => self.frames,
            AttnKind::Cross => 1,
        };
        let mut b = blocks(w, rows);
        let n = self.generations();
        if b.len() < n {
            return Tensor::cat(b, 0); // not a lockstep batch: nothing to edit
        }
        let (s, e) = (b.len() - n, b.len() - n + 1);
        match site.kind {
            AttnKind::Temporal | AttnKind::Skeletal => {
                if self.fraction() < self.self_attn_fraction {
                    // Mirroring injects the source's structure mirrored too: the
                    // source's own pins the source's arm in place (docs/editing.md).
                    b[e] = match &self.cross {
                        CrossEdit::Mirror { mode } => mirror_self(b[s].clone(), site.kind, *mode),
                        _ => b[s].clone(),
                    };
                }
            }
            AttnKind::Cross => {
                let own = if self.free { b[e + 1].clone() } else { b[e].clone() };
                b[e] = self.edit_cross(b[s].clone(), own);
                for (k, blk) in [(0, &b[s]), (1, &b[e])] {
                    let m = blk.clone().mean_dim(1).squeeze_dims::<2>(&[0, 1]);
                    self.heat[k] = Some(match self.heat[k].take() {
                        Some(h) => h + m,
                        None => m,
                    });
                }
                self.heat_count += 1;
            }
        }
        Tensor::cat(b, 0)
    }

    /// It changes only the edit's conditional rows, from the source's (and the free branch's).
    fn watched(&self) -> Watched {
        Watched::CondHalf
    }
}

/// The controller of plain generation: records the cross maps of the
/// conditional branch (batch `[uncond × B, cond × B]`) for the heat maps,
/// one per generated motion.
pub struct HeatMap {
    /// [B, T·7, L]: the sum over steps and layers of the head-mean maps.
    pub sum: Option<Tensor<3>>,
    pub count: usize,
    rows: usize,
}

impl HeatMap {
    /// Records the last `rows` rows of every cross-attention batch.
    pub fn new(rows: usize) -> Self {
        HeatMap { sum: None, count: 0, rows }
    }
}

impl AttentionController for HeatMap {
    fn attention(&mut self, site: AttnSite, w: Tensor<4>) -> Tensor<4> {
        if site.kind == AttnKind::Cross {
            let n = w.dims()[0];
            let m = w.clone().narrow(0, n - self.rows, self.rows).mean_dim(1).squeeze_dims::<3>(&[1]);
            self.sum = Some(match self.sum.take() {
                Some(h) => h + m,
                None => m,
            });
            self.count += 1;
        }
        w
    }

    /// It records the last `rows` rows, the conditional half when `rows` is B.
    fn watched(&self) -> Watched {
        Watched::CondHalf
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::{Device, Distribution};

    fn map(device: &Device) -> Tensor<4> {
        Tensor::random([1, 2, 4 * 7, 5], Distribution::Uniform(0.0, 1.0), device)
    }

    #[test]
    fn mirroring_twice_is_the_identity() {
        let d = Device::default();
        let w = map(&d);
        for mode in [MirrorMode::Lower, MirrorMode::Upper, MirrorMode::All] {
            let back = mirror_rows(mirror_rows(w.clone(), mode), mode);
            let e: f32 = (back - w.clone()).abs().max().into_scalar();
            assert_eq!(e, 0.0);
            let once: f32 = (mirror_rows(w.clone(), mode) - w.clone()).abs().max().into_scalar();
            assert!(once > 0.0, "{mode:?} changed nothing");
        }
        assert_eq!(MirrorMode::Lower.permutation(), [0, 2, 1, 3, 4, 5, 6]);
        assert_eq!(MirrorMode::All.permutation(), [0, 2, 1, 3, 5, 4, 6]);
    }

    #[test]
    fn mirrored_self_attention_takes_the_counterpart_parts() {
        let d = Device::default();
        let temporal = Tensor::<4>::random([7, 2, 4, 4], Distribution::Uniform(0.0, 1.0), &d);
        let skeletal = Tensor::<4>::random([3, 2, 7, 7], Distribution::Uniform(0.0, 1.0), &d);
        let e = |a: Tensor<4>, b: Tensor<4>| -> f32 { (a - b).abs().max().into_scalar() };
        let t = mirror_self(temporal.clone(), AttnKind::Temporal, MirrorMode::Upper);
        assert_eq!(e(t.clone().narrow(0, 4, 1), temporal.clone().narrow(0, 5, 1)), 0.0, "left arm takes the right's");
        assert_eq!(e(t.narrow(0, 1, 1), temporal.clone().narrow(0, 1, 1)), 0.0, "legs stay");
        let m = mirror_self(skeletal.clone(), AttnKind::Skeletal, MirrorMode::All);
        // Entry (left arm → left leg) is the source's (right arm → right leg).
        let at = |w: &Tensor<4>, i: usize, j: usize| -> f32 {
            w.clone().narrow(2, i, 1).narrow(3, j, 1).sum().into_scalar()
        };
        assert_eq!(at(&m, 4, 1), at(&skeletal, 5, 2));
        let back = mirror_self(m, AttnKind::Skeletal, MirrorMode::All);
        assert_eq!(e(back, skeletal), 0.0, "twice is the identity");
    }

    #[test]
    fn reweight_by_one_changes_nothing() {
        let d = Device::default();
        let (src, own) = (map(&d), map(&d));
        let c = EditController::new(CrossEdit::Reweight { tokens: vec![2, 3], scale: 1.0 }, 0.2, 50, 4);
        let e: f32 = (c.edit_cross(src.clone(), own) - src.clone()).abs().max().into_scalar();
        assert_eq!(e, 0.0);
        let c = EditController::new(CrossEdit::Reweight { tokens: vec![2], scale: -2.0 }, 0.2, 50, 4);
        let out = c.edit_cross(src.clone(), src.clone());
        let col: f32 = (out.narrow(3, 2, 1) + src.narrow(3, 2, 1) * 2.0).abs().max().into_scalar();
        assert!(col < 1e-6);
    }

    #[test]
    fn refine_takes_aligned_source_columns() {
        let d = Device::default();
        let (src, own) = (map(&d), map(&d));
        let c =
            EditController::new(CrossEdit::Refine { map: vec![Some(0), Some(1), None, Some(2), Some(3)] }, 0.2, 50, 4);
        let out = c.edit_cross(src.clone(), own.clone());
        let e = |a: Tensor<4>, b: Tensor<4>| -> f32 { (a - b).abs().max().into_scalar() };
        assert_eq!(e(out.clone().narrow(3, 0, 2), src.clone().narrow(3, 0, 2)), 0.0);
        assert_eq!(e(out.clone().narrow(3, 2, 1), own.narrow(3, 2, 1)), 0.0);
        assert_eq!(e(out.narrow(3, 3, 2), src.narrow(3, 2, 2)), 0.0);
    }

    #[test]
    fn only_edits_that_read_target_maps_run_a_free_branch() {
        let columns: Vec<Vec<(usize, f32)>> = (0..5).map(|j| vec![(j, 1.0)]).collect();
        let swap = CrossEdit::WordSwap { fraction: 0.2, columns };
        assert!(!swap.needs_free_branch(0.2), "after tau nothing is injected: own maps are M*");
        assert!(swap.needs_free_branch(0.5), "self-attention injected past tau");
        assert!(CrossEdit::Refine { map: vec![] }.needs_free_branch(0.0));
        assert!(!CrossEdit::Mirror { mode: MirrorMode::All }.needs_free_branch(1.0));
        assert!(!CrossEdit::Reweight { tokens: vec![1], scale: 2.0 }.needs_free_branch(1.0));
    }

    #[test]
    fn refinement_takes_new_tokens_from_the_free_branch() {
        // Conditional half [source, edit, free] of a cross map: edit = aligned source columns, new ones from free.
        let d = Device::default();
        let (src, own, free) = (map(&d), map(&d), map(&d));
        let mut c =
            EditController::new(CrossEdit::Refine { map: vec![Some(0), None, Some(1), Some(2), Some(3)] }, 0.0, 50, 4);
        assert_eq!(c.generations(), 3);
        let site = AttnSite { layer: 0, kind: AttnKind::Cross };
        let out = c.attention(site, Tensor::cat(vec![src.clone(), own.clone(), free.clone()], 0));
        let e = |a: Tensor<4>, b: Tensor<4>| -> f32 { (a - b).abs().max().into_scalar() };
        let edited = out.clone().narrow(0, 1, 1);
        assert_eq!(e(edited.clone().narrow(3, 1, 1), free.clone().narrow(3, 1, 1)), 0.0);
        assert_eq!(e(edited.narrow(3, 2, 3), src.clone().narrow(3, 1, 3)), 0.0);
        assert_eq!(e(out.clone().narrow(0, 0, 1), src), 0.0, "the source is left alone");
        assert_eq!(e(out.narrow(0, 2, 1), free), 0.0, "the free branch is left alone");
    }

    #[test]
    fn word_swap_uses_source_maps_early_only() {
        let d = Device::default();
        let (src, own) = (map(&d), map(&d));
        let columns = (0..5).map(|j| vec![(j, 1.0)]).collect();
        let mut c = EditController::new(CrossEdit::WordSwap { fraction: 0.2, columns }, 0.2, 50, 4);
        c.step = 9;
        assert_eq!((c.edit_cross(src.clone(), own.clone()) - src.clone()).abs().max().into_scalar::<f32>(), 0.0);
        c.step = 10;
        assert_eq!((c.edit_cross(src, own.clone()) - own).abs().max().into_scalar::<f32>(), 0.0);
    }
}
