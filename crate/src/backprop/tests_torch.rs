//! One denoiser layer against the official PyTorch `STTransformerLayer`: the
//! same weights (`tests/fixtures/torch/denoiser_layer.safetensors`, written by
//! `scripts/fixtures/torch_layer_grads.py`), the forward of `denoiser::layer`
//! and of the hand-written layer, and the hand-written gradients of
//! `sum(output · R)` for every weight and input.

use super::attention::{Groups, Rows};
use super::layer::{Ctx, LayerParams};
use super::ops;
use crate::denoiser::layer::{LayerConfig, Masks, StTransformerLayer};
use crate::denoiser::NoControl;
use burn::module::Param;
use burn::nn::{LayerNorm, Linear};
use burn::optim::GradientsParams;
use burn::tensor::{Device, Tensor, TensorData};
use std::collections::HashMap;

const FIXTURE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/fixtures/torch/denoiser_layer.safetensors");
const B: usize = 2;
const T: usize = 3;
const J: usize = 7;
const D: usize = 16;
const L: usize = 5;

struct Fixture(HashMap<String, (Vec<f32>, Vec<usize>)>);

impl Fixture {
    fn load() -> Self {
        let bytes = std::fs::read(FIXTURE).expect("the torch fixture");
        let st = safetensors::SafeTensors::deserialize(&bytes).expect("a safetensors file");
        let mut map = HashMap::new();
        for (name, view) in st.tensors() {
            let v = view.data().chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
            map.insert(name.to_string(), (v, view.shape().to_vec()));
        }
        Fixture(map)
    }

    fn get(&self, name: &str) -> &[f32] {
        &self.0.get(name).unwrap_or_else(|| panic!("{name} in the fixture")).0
    }

    /// A torch `[out, in]` matrix as burn's `[in, out]`.
    fn transposed(&self, name: &str) -> Vec<f32> {
        let (v, shape) = &self.0[name];
        let (o, i) = (shape[0], shape[1]);
        (0..i * o).map(|k| v[(k % o) * i + k / o]).collect()
    }
}

fn set_linear(l: &mut Linear, f: &Fixture, torch: &str, dev: &Device) {
    let [i, o] = l.weight.dims();
    l.weight = Param::from_data(TensorData::new(f.transposed(&format!("param.{torch}.weight")), [i, o]), dev);
    l.bias = Some(Param::from_data(TensorData::new(f.get(&format!("param.{torch}.bias")).to_vec(), [o]), dev));
}

fn set_norm(n: &mut LayerNorm, f: &Fixture, torch: &str, dev: &Device) {
    n.gamma = Param::from_data(TensorData::new(f.get(&format!("param.{torch}.weight")).to_vec(), [D]), dev);
    n.beta = Some(Param::from_data(TensorData::new(f.get(&format!("param.{torch}.bias")).to_vec(), [D]), dev));
}

/// Our layer's Linear and LayerNorm fields, each with the official name it holds.
type Named<'a> = (Vec<(&'a mut Linear, String)>, Vec<(&'a mut LayerNorm, &'static str)>);

fn mapping(l: &mut StTransformerLayer) -> Named<'_> {
    let mut lins = Vec::new();
    for (a, name) in
        [(&mut l.temp_attn, "temp_attn"), (&mut l.skel_attn, "skel_attn"), (&mut l.cross_attn, "cross_attn")]
    {
        for (lin, w) in [(&mut a.wq, "Wq"), (&mut a.wk, "Wk"), (&mut a.wv, "Wv"), (&mut a.wo, "Wo")] {
            lins.push((lin, format!("{name}.{w}")));
        }
    }
    for (film, name) in [
        (&mut l.temp_film, "temp_film"),
        (&mut l.skel_film, "skel_film"),
        (&mut l.cross_film, "cross_film"),
        (&mut l.ffn_film, "ffn_film"),
    ] {
        lins.push((&mut film.linear, format!("{name}.linear.1")));
    }
    lins.push((&mut l.ffn1, "ffn_linear1".into()));
    lins.push((&mut l.ffn2, "ffn_linear2".into()));
    let norms = vec![
        (&mut l.temp_norm, "temp_norm"),
        (&mut l.skel_norm, "skel_norm"),
        (&mut l.cross_norm, "cross_src_norm"),
        (&mut l.memory_norm, "cross_tgt_norm"),
        (&mut l.ffn_norm, "ffn_norm"),
    ];
    (lins, norms)
}

fn official_layer(f: &Fixture, dev: &Device) -> StTransformerLayer {
    let mut layer = LayerConfig { dim: D, heads: 2, ff_dim: 32, dropout: 0.0 }.init(dev);
    let (lins, norms) = mapping(&mut layer);
    for (l, name) in lins {
        set_linear(l, f, &name, dev);
    }
    for (n, name) in norms {
        set_norm(n, f, name, dev);
    }
    layer
}

fn assert_close(what: &str, got: &[f32], want: &[f32]) {
    assert_eq!(got.len(), want.len(), "{what}: lengths");
    let scale = want.iter().fold(0f32, |m, v| m.max(v.abs())).max(1e-3);
    let worst = got.iter().zip(want).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
    // The absolute floor covers gradients that are zero up to rounding (a key bias under softmax).
    assert!(worst <= 1e-4 * scale + 1e-6, "{what}: largest difference {worst} (largest value {scale})");
}

const MOTION: [usize; B] = [3, 2];
const TEXT: [usize; B] = [5, 3];

#[test]
fn burn_layer_forward_matches_the_official_layer() {
    let f = Fixture::load();
    let dev = Device::flex();
    let layer = official_layer(&f, &dev);
    let x = Tensor::<4>::from_data(TensorData::new(f.get("x").to_vec(), [B, T, J, D]), &dev);
    let memory = Tensor::<3>::from_data(TensorData::new(f.get("memory").to_vec(), [B, L, D]), &dev);
    let cond = Tensor::<2>::from_data(TensorData::new(f.get("cond").to_vec(), [B, D]), &dev);
    let additive = |valid: &[usize], n: usize, rows: usize, per: usize| {
        let m: Vec<f32> = (0..rows * n).map(|k| if k % n < valid[k / n / per] { 0.0 } else { -1e9 }).collect();
        Tensor::<4>::from_data(TensorData::new(m, [rows, 1, 1, n]), &dev)
    };
    let masks = Masks { frames: Some(additive(&MOTION, T, B * J, J)), text: Some(additive(&TEXT, L, B, 1)) };
    let out = layer.forward(x, memory, cond, &masks, 0, &mut NoControl);
    assert_close("burn forward", &out.into_data().try_into_vec::<f32>().unwrap(), f.get("out"));
}

#[test]
fn hand_written_layer_matches_the_official_forward_and_gradients() {
    let f = Fixture::load();
    let dev = Device::flex();
    let mut layer = official_layer(&f, &dev);
    let per = T * J;
    let heads = 2;
    // The groups `backprop::denoiser` builds: temporal per body part, skeletal per frame, cross per row.
    let groups = [
        Groups::new(
            (0..B * J).map(|g| Rows { start: (g / J) * per + g % J, stride: J, len: T }).collect(),
            (0..B * J).map(|g| Rows { start: (g / J) * per + g % J, stride: J, len: MOTION[g / J] }).collect(),
            heads,
        ),
        Groups::new(
            (0..B * T).map(|g| Rows { start: g * J, stride: 1, len: J }).collect(),
            (0..B * T).map(|g| Rows { start: g * J, stride: 1, len: J }).collect(),
            heads,
        ),
        Groups::new(
            (0..B).map(|i| Rows { start: i * per, stride: 1, len: per }).collect(),
            (0..B).map(|i| Rows { start: TEXT[..i].iter().sum(), stride: 1, len: TEXT[i] }).collect(),
            heads,
        ),
    ];
    // The memory holds the valid tokens only, one row after another.
    let memory: Vec<f32> = (0..B).flat_map(|i| f.get("memory")[i * L * D..(i * L + TEXT[i]) * D].to_vec()).collect();
    let cond = f.get("cond");
    let mut ctx = Ctx::new(D, heads, per, 0.0, groups, ops::silu(cond), 0);
    let mut params = LayerParams::of(&layer);
    let mut x = f.get("x").to_vec();
    let tape = params.forward(&mut x, &memory, &mut ctx);
    assert_close("hand-written forward", &x, f.get("out"));

    let mut dx = f.get("r").to_vec();
    let (mut dmemory, mut dsilu) = (vec![0f32; memory.len()], vec![0f32; B * D]);
    params.backward(&mut dx, tape, &mut dmemory, &mut dsilu, &ctx);
    assert_close("d x", &dx, f.get("grad.x"));
    let want_memory: Vec<f32> =
        (0..B).flat_map(|i| f.get("grad.memory")[i * L * D..(i * L + TEXT[i]) * D].to_vec()).collect();
    assert_close("d memory (valid tokens)", &dmemory, &want_memory);
    // The official FiLMs apply SiLU themselves: d cond = d SiLU(cond) · SiLU'(cond).
    assert_close("d cond", &ops::silu_backward(&dsilu, cond), f.get("grad.cond"));
    let padded: f32 =
        (0..B).flat_map(|i| f.get("grad.memory")[(i * L + TEXT[i]) * D..(i + 1) * L * D].to_vec()).map(f32::abs).sum();
    assert!(padded < 1e-6, "the padded tokens get no gradient in the reference either ({padded})");

    let mut grads = GradientsParams::new();
    params.register(&mut grads, &dev);
    let (lins, norms) = mapping(&mut layer);
    assert_eq!(lins.len() + norms.len(), 23);
    let g = |id, rank: usize| -> Vec<f32> {
        match rank {
            1 => grads.get::<1>(id).expect("a gradient").into_data().try_into_vec::<f32>().unwrap(),
            _ => grads.get::<2>(id).expect("a gradient").into_data().try_into_vec::<f32>().unwrap(),
        }
    };
    for (l, name) in lins {
        assert_close(&format!("d {name}.weight"), &g(l.weight.id, 2), &f.transposed(&format!("grad.{name}.weight")));
        let bias = l.bias.as_ref().expect("a bias").id;
        assert_close(&format!("d {name}.bias"), &g(bias, 1), f.get(&format!("grad.{name}.bias")));
    }
    for (n, name) in norms {
        assert_close(&format!("d {name}.weight"), &g(n.gamma.id, 1), f.get(&format!("grad.{name}.weight")));
        let beta = n.beta.as_ref().expect("a bias").id;
        assert_close(&format!("d {name}.bias"), &g(beta, 1), f.get(&format!("grad.{name}.bias")));
    }
}
