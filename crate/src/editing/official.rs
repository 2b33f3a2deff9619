//! The official `edit()` (SALAD's `t2m.py`) written out pass by pass, as the
//! reference the lockstep controller is tested against: the source's maps
//! recorded from its own pass, M* from a guided pass of the edited latent
//! under the target prompt with nothing injected, then the injected pass.

use super::{CrossEdit, EditController};
use crate::denoiser::{AttentionController, AttnKind, AttnSite, Conditioning, Denoiser, NoControl};
use burn::tensor::{Device, Distribution, Tensor};
use std::collections::HashMap;

/// Rows of one generation in a map of `kind`.
fn rows(kind: AttnKind, frames: usize) -> usize {
    match kind {
        AttnKind::Temporal => 7,
        AttnKind::Skeletal => frames,
        AttnKind::Cross => 1,
    }
}

/// Sees `[uncond, cond]` of one generation whole and records the conditional maps.
struct Record {
    frames: usize,
    maps: HashMap<(usize, AttnKind), Tensor<4>>,
}

impl AttentionController for Record {
    fn attention(&mut self, site: AttnSite, w: Tensor<4>) -> Tensor<4> {
        let r = rows(site.kind, self.frames);
        self.maps.insert((site.layer, site.kind), w.clone().narrow(0, r, r));
        w
    }
}

/// Replaces the conditional maps of `[uncond, cond]` as the official
/// `cfg_step(…, fixed_sa, fixed_ta, fixed_ca)` does.
struct Inject<'a> {
    ctrl: &'a EditController,
    source: &'a HashMap<(usize, AttnKind), Tensor<4>>,
    free: &'a HashMap<(usize, AttnKind), Tensor<4>>,
}

impl AttentionController for Inject<'_> {
    fn attention(&mut self, site: AttnSite, w: Tensor<4>) -> Tensor<4> {
        let r = rows(site.kind, self.ctrl.frames);
        let src = self.source[&(site.layer, site.kind)].clone();
        let fixed = match site.kind {
            AttnKind::Cross => self.ctrl.edit_cross(src, self.free[&(site.layer, site.kind)].clone()),
            _ if (self.ctrl.step as f64 / self.ctrl.steps as f64) < self.ctrl.self_attn_fraction => src,
            _ => return w,
        };
        Tensor::cat(vec![w.narrow(0, 0, r), fixed], 0)
    }
}

/// A prompt's features padded to a common token count, with its own count.
#[derive(Clone)]
struct Prompt(Tensor<3>, usize);

/// Prompts as one batch, padded keys masked (as CLIP's 77 fixed tokens give
/// every official map the same width).
fn padded(prompts: &[&Prompt], frames: usize) -> Conditioning {
    Conditioning {
        text: Tensor::cat(prompts.iter().map(|p| p.0.clone()).collect(), 0),
        text_lengths: prompts.iter().map(|p| p.1).collect(),
        motion_lengths: vec![frames; prompts.len()],
    }
}

/// One step of both: the lockstep batch's edited predictions `[uncond, cond]`
/// and the reference's, for latents `zs`, `ze` [1, T, 7, C].
fn both(
    m: &Denoiser,
    ctrl: &mut EditController,
    texts: [&Prompt; 3],
    zs: &Tensor<4>,
    ze: &Tensor<4>,
    t: usize,
) -> (Tensor<4>, Tensor<4>) {
    let frames = ctrl.frames;
    let cond = |prompts: &[&Prompt]| padded(prompts, frames);
    let [uncond, src, tgt] = texts;
    let n = ctrl.generations();
    let half = [zs.clone(), ze.clone(), ze.clone()];
    let prompts: Vec<&Prompt> = [uncond; 3].into_iter().take(n).chain([src, tgt, tgt].into_iter().take(n)).collect();
    let x = Tensor::cat(half.iter().take(n).chain(half.iter().take(n)).cloned().collect(), 0);
    let lock = m.forward(x, &vec![t; 2 * n], &cond(&prompts), ctrl);
    let lock = Tensor::cat(vec![lock.clone().narrow(0, 1, 1), lock.narrow(0, n + 1, 1)], 0);

    let pair = |z: &Tensor<4>| Tensor::cat(vec![z.clone(), z.clone()], 0);
    let mut source = Record { frames, maps: HashMap::new() };
    m.forward(pair(zs), &[t; 2], &cond(&[uncond, src]), &mut source);
    let mut free = Record { frames, maps: HashMap::new() };
    m.forward(pair(ze), &[t; 2], &cond(&[uncond, tgt]), &mut free);
    let mut inject = Inject { ctrl, source: &source.maps, free: &free.maps };
    let reference = m.forward(pair(ze), &[t; 2], &cond(&[uncond, tgt]), &mut inject);
    (lock, reference)
}

#[test]
fn lockstep_edits_equal_the_official_pass_by_pass_edit() {
    let device = Device::default();
    let cfg = crate::denoiser::DenoiserConfig {
        dim: 32,
        heads: 4,
        ff_dim: 64,
        layers: 3,
        ..crate::denoiser::DenoiserConfig::paper()
    };
    let m = cfg.init(&device).unwrap();
    let frames = 5;
    let text = |l: usize| {
        let valid = Tensor::<3>::random([1, l, 384], Distribution::Normal(0.0, 1.0), &device);
        Prompt(Tensor::cat(vec![valid, Tensor::zeros([1, 6 - l, 384], &device)], 1), l)
    };
    let (uncond, src, tgt) = (text(2), text(5), text(6));
    let zs = Tensor::<4>::random([1, frames, 7, 32], Distribution::Normal(0.0, 1.0), &device);
    let ze = Tensor::<4>::random([1, frames, 7, 32], Distribution::Normal(0.0, 1.0), &device);
    let swap =
        |fraction: f64| CrossEdit::WordSwap { fraction, columns: (0..6).map(|j| vec![(j.min(4), 1.0)]).collect() };
    let refine = CrossEdit::Refine { map: vec![Some(0), Some(1), None, Some(2), Some(3), Some(4)] };
    // (edit, self-attention fraction, step of 10): before and after τ, with
    // self-attention injected past τ, refinement with and without it.
    let cases =
        [(swap(0.2), 0.2, 1), (swap(0.2), 0.2, 5), (swap(0.2), 0.6, 4), (refine.clone(), 0.2, 1), (refine, 0.0, 6)];
    for (cross, self_attn, step) in cases {
        let mut ctrl = EditController::new(cross.clone(), self_attn, 10, frames);
        ctrl.step = step;
        let (lock, reference) = both(&m, &mut ctrl, [&uncond, &src, &tgt], &zs, &ze, 700);
        let d: f32 = (lock.clone() - reference.clone()).abs().max().into_scalar();
        assert!(d < 1e-5, "{cross:?} at step {step}, self-attention {self_attn}: lockstep differs by {d}");
        // The edit acted: the injected pass is not the target's plain pass.
        let pair = |z: &Tensor<4>| Tensor::cat(vec![z.clone(), z.clone()], 0);
        let plain = m.forward(pair(&ze), &[700; 2], &padded(&[&uncond, &tgt], frames), &mut NoControl);
        let moved: f32 = (reference - plain).abs().max().into_scalar();
        let after_everything = step as f64 / 10.0 >= self_attn
            && matches!(cross, CrossEdit::WordSwap { fraction, .. } if step as f64 / 10.0 >= fraction);
        assert_eq!(moved > 1e-5, !after_everything, "{cross:?} at step {step}: moved {moved}");
    }
}
