//! The skeleto-temporal layer's forward with what its backward needs kept,
//! and that backward (the same sub-blocks as `denoiser::layer`).

use super::attention::{self, AttentionTape, Groups};
use super::ops::{self, DropMask};
use super::params::{Lin, Norm, NormTape};
use crate::denoiser::layer::StTransformerLayer;

/// The shapes and settings one forward shares across its layers.
pub struct Ctx {
    pub d: usize,
    pub heads: usize,
    /// Token rows per batch row (T · 7).
    pub per: usize,
    pub dropout: f64,
    pub temporal: Groups,
    pub skeletal: Groups,
    pub cross: Groups,
    /// SiLU of the timestep embedding, [B, D]: every FiLM's input.
    pub silu_emb: Vec<f32>,
    seed: u64,
}

impl Ctx {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        d: usize,
        heads: usize,
        per: usize,
        dropout: f64,
        groups: [Groups; 3],
        silu_emb: Vec<f32>,
        seed: u64,
    ) -> Self {
        let [temporal, skeletal, cross] = groups;
        Ctx { d, heads, per, dropout, temporal, skeletal, cross, silu_emb, seed }
    }

    fn groups(&self, site: Site) -> &Groups {
        match site {
            Site::Temporal => &self.temporal,
            Site::Skeletal => &self.skeletal,
            Site::Cross => &self.cross,
        }
    }

    /// A fresh dropout mask for the next site.
    pub fn mask(&mut self) -> Option<DropMask> {
        self.seed = self.seed.wrapping_add(0x632B_E59B_D9B4_E019);
        DropMask::new(self.dropout, self.seed)
    }
}

struct Attn {
    q: Lin,
    k: Lin,
    v: Lin,
    o: Lin,
}

/// One layer's parameters and gradients.
pub struct LayerParams {
    temp_norm: Norm,
    temp: Attn,
    temp_film: Lin,
    skel_norm: Norm,
    skel: Attn,
    skel_film: Lin,
    cross_norm: Norm,
    memory_norm: Norm,
    cross: Attn,
    cross_film: Lin,
    ffn_norm: Norm,
    ffn1: Lin,
    ffn2: Lin,
    ffn_film: Lin,
}

struct AttnTape {
    norm: NormTape,
    a: Vec<f32>,
    q: Vec<f32>,
    k: Vec<f32>,
    v: Vec<f32>,
    /// The cross-attention's normalised memory and its norm.
    memory: Option<(Vec<f32>, NormTape)>,
    attn: AttentionTape,
    o: Vec<f32>,
    h: Vec<f32>,
    drop: Option<DropMask>,
    ss: Vec<f32>,
}

struct FfnTape {
    norm: NormTape,
    a: Vec<f32>,
    f1: Vec<f32>,
    h: Vec<f32>,
    drop: Option<DropMask>,
    ss: Vec<f32>,
}

pub struct LayerTape {
    temp: AttnTape,
    skel: AttnTape,
    cross: AttnTape,
    ffn: FfnTape,
}

#[derive(Clone, Copy)]
enum Site {
    Temporal,
    Skeletal,
    Cross,
}

impl LayerParams {
    pub fn of(l: &StTransformerLayer) -> Self {
        let attn = |a: &crate::denoiser::attention::MultiHeadAttention| Attn {
            q: Lin::of(&a.wq),
            k: Lin::of(&a.wk),
            v: Lin::of(&a.wv),
            o: Lin::of(&a.wo),
        };
        LayerParams {
            temp_norm: Norm::of(&l.temp_norm),
            temp: attn(&l.temp_attn),
            temp_film: Lin::of(&l.temp_film.linear),
            skel_norm: Norm::of(&l.skel_norm),
            skel: attn(&l.skel_attn),
            skel_film: Lin::of(&l.skel_film.linear),
            cross_norm: Norm::of(&l.cross_norm),
            memory_norm: Norm::of(&l.memory_norm),
            cross: attn(&l.cross_attn),
            cross_film: Lin::of(&l.cross_film.linear),
            ffn_norm: Norm::of(&l.ffn_norm),
            ffn1: Lin::of(&l.ffn1),
            ffn2: Lin::of(&l.ffn2),
            ffn_film: Lin::of(&l.ffn_film.linear),
        }
    }

    pub fn register(self, grads: &mut burn::optim::GradientsParams, device: &burn::tensor::Device) {
        let lins = [self.temp_film, self.skel_film, self.cross_film, self.ffn1, self.ffn2, self.ffn_film];
        for a in [self.temp, self.skel, self.cross] {
            for l in [a.q, a.k, a.v, a.o] {
                l.register(grads, device);
            }
        }
        lins.into_iter().for_each(|l| l.register(grads, device));
        for n in [self.temp_norm, self.skel_norm, self.cross_norm, self.memory_norm, self.ffn_norm] {
            n.register(grads, device);
        }
    }

    /// The sub-block's norm, attention and FiLM, and the memory norm.
    fn parts(&mut self, site: Site) -> (&mut Norm, &mut Attn, &mut Lin, &mut Norm) {
        let m = &mut self.memory_norm;
        match site {
            Site::Temporal => (&mut self.temp_norm, &mut self.temp, &mut self.temp_film, m),
            Site::Skeletal => (&mut self.skel_norm, &mut self.skel, &mut self.skel_film, m),
            Site::Cross => (&mut self.cross_norm, &mut self.cross, &mut self.cross_film, m),
        }
    }

    /// `x` [B·T·7, D] in place, `memory` [valid text tokens, D].
    pub fn forward(&mut self, x: &mut [f32], memory: &[f32], ctx: &mut Ctx) -> LayerTape {
        let temp = self.attn_forward(Site::Temporal, x, None, ctx);
        let skel = self.attn_forward(Site::Skeletal, x, None, ctx);
        let cross = self.attn_forward(Site::Cross, x, Some(memory), ctx);
        let (a, norm) = self.ffn_norm.forward(x);
        let f1 = self.ffn1.forward(&a);
        let mut h = self.ffn2.forward(&ops::gelu(&f1));
        let drop = ctx.mask();
        if let Some(m) = drop {
            m.apply(&mut h);
        }
        let ss = self.ffn_film.forward(&ctx.silu_emb);
        ops::film_residual(x, &h, &ss, ctx.d, ctx.per);
        LayerTape { temp, skel, cross, ffn: FfnTape { norm, a, f1, h, drop, ss } }
    }

    fn attn_forward(&mut self, site: Site, x: &mut [f32], memory: Option<&[f32]>, ctx: &mut Ctx) -> AttnTape {
        let (norm, attn, film, memory_norm) = self.parts(site);
        let (a, norm_tape) = norm.forward(x);
        let q = attn.q.forward(&a);
        let memory = memory.map(|m| memory_norm.forward(m));
        let src = memory.as_ref().map_or(&a, |(m, _)| m);
        let (k, v) = (attn.k.forward(src), attn.v.forward(src));
        let attn_drop = ctx.mask();
        let groups = ctx.groups(site);
        let (o, attn_tape) = attention::forward(&q, &k, &v, ctx.d, ctx.heads, groups, attn_drop);
        let mut h = attn.o.forward(&o);
        let drop = ctx.mask();
        if let Some(m) = drop {
            m.apply(&mut h);
        }
        let ss = film.forward(&ctx.silu_emb);
        ops::film_residual(x, &h, &ss, ctx.d, ctx.per);
        AttnTape { norm: norm_tape, a, q, k, v, memory, attn: attn_tape, o, h, drop, ss }
    }

    /// From the gradient at the layer's output to the one at its input (in
    /// place); adds into `dmemory` and `dsilu_emb`.
    pub fn backward(&mut self, dx: &mut [f32], tape: LayerTape, dmemory: &mut [f32], dsilu_emb: &mut [f32], ctx: &Ctx) {
        let t = tape.ffn;
        let (mut dh, dss) = ops::film_backward(dx, &t.h, &t.ss, ctx.d, ctx.per);
        film_param_backward(&mut self.ffn_film, &dss, ctx, dsilu_emb);
        if let Some(m) = t.drop {
            m.apply(&mut dh);
        }
        // dh · W2ᵀ first, so GELU and its derivative come from one pass over f1.
        let mut dg = vec![0f32; t.f1.len()];
        ops::matmul(&mut dg, &dh, &self.ffn2.w, t.f1.len() / self.ffn2.i, self.ffn2.o, self.ffn2.i, false, true, false);
        let g = ops::gelu_with_backward(&mut dg, &t.f1);
        self.ffn2.backward(&dh, &g, false);
        drop(g);
        let da = self.ffn1.backward(&dg, &t.a, true).expect("dx");
        self.ffn_norm.backward(&da, &t.norm, dx);
        self.attn_backward(Site::Cross, dx, tape.cross, Some(dmemory), dsilu_emb, ctx);
        self.attn_backward(Site::Skeletal, dx, tape.skel, None, dsilu_emb, ctx);
        self.attn_backward(Site::Temporal, dx, tape.temp, None, dsilu_emb, ctx);
    }

    fn attn_backward(
        &mut self,
        site: Site,
        dx: &mut [f32],
        t: AttnTape,
        dmemory: Option<&mut [f32]>,
        dsilu_emb: &mut [f32],
        ctx: &Ctx,
    ) {
        let (norm, attn, film, memory_norm) = self.parts(site);
        let (mut dh, dss) = ops::film_backward(dx, &t.h, &t.ss, ctx.d, ctx.per);
        film_param_backward(film, &dss, ctx, dsilu_emb);
        if let Some(m) = t.drop {
            m.apply(&mut dh);
        }
        let d_o = attn.o.backward(&dh, &t.o, true).expect("dx");
        let groups = ctx.groups(site);
        let (dq, dk, dv) = attention::backward(&d_o, &t.q, &t.k, &t.v, ctx.d, ctx.heads, groups, &t.attn);
        let mut da = attn.q.backward(&dq, &t.a, true).expect("dx");
        match (t.memory, dmemory) {
            (Some((m, m_tape)), Some(dmemory)) => {
                let mut dm = attn.k.backward(&dk, &m, true).expect("dx");
                ops::add_assign(&mut dm, &attn.v.backward(&dv, &m, true).expect("dx"));
                memory_norm.backward(&dm, &m_tape, dmemory);
            }
            _ => {
                ops::add_assign(&mut da, &attn.k.backward(&dk, &t.a, true).expect("dx"));
                ops::add_assign(&mut da, &attn.v.backward(&dv, &t.a, true).expect("dx"));
            }
        }
        norm.backward(&da, &t.norm, dx);
    }
}

/// A FiLM's linear map from SiLU(embedding): its gradients, and d SiLU(embedding).
fn film_param_backward(film: &mut Lin, dss: &[f32], ctx: &Ctx, dsilu_emb: &mut [f32]) {
    let d = film.backward(dss, &ctx.silu_emb, true).expect("dx");
    dsilu_emb.iter_mut().zip(d).for_each(|(a, b)| *a += b);
}
