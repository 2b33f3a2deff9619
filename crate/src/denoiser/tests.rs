use super::*;
use burn::module::Module;
use burn::tensor::{Device, Distribution, Tensor};

fn cond(b: usize, l: usize, text_dim: usize, device: &Device) -> Conditioning {
    Conditioning {
        text: Tensor::random([b, l, text_dim], Distribution::Normal(0.0, 1.0), device),
        text_lengths: vec![l; b],
        motion_lengths: vec![16; b],
    }
}

/// A small network for the tests: D 32, 4 heads, 3 layers.
fn tiny() -> DenoiserConfig {
    DenoiserConfig { dim: 32, heads: 4, ff_dim: 64, layers: 3, ..DenoiserConfig::paper() }
}

#[test]
fn paper_preset_parameter_count() {
    let device = Device::default();
    let m = DenoiserConfig::paper().init(&device).unwrap();
    let n = m.num_params();
    println!("paper denoiser: {n} parameters");
    // The official model (9.89 M without CLIP), counted from its modules:
    // input MLP 74,240; output head 74,528; timestep MLP 131,584; CLIP-512
    // projection 131,328; per layer 4·3 attention linears 789,504 + 5 norms
    // 2,560 + FFN 525,568 + 4 FiLMs 526,336 = 1,843,968, five layers; two skip
    // linears 262,656. Total 9,894,176. Ours projects 384-wide MiniLM features.
    let official_text_proj = 512 * 256 + 256;
    let ours_text_proj = 384 * 256 + 256;
    assert_eq!(n + official_text_proj - ours_text_proj, 9_894_176, "{n}");
}

#[test]
fn shapes_and_masks() {
    let device = Device::default();
    let cfg = tiny();
    let m = cfg.init(&device).unwrap();
    let z = Tensor::<4>::random([2, 16, 7, 32], Distribution::Normal(0.0, 1.0), &device);
    let out = m.forward(z, &[10, 500], &cond(2, 9, 384, &device), &mut NoControl);
    assert_eq!(out.dims(), [2, 16, 7, 32]);
    assert!(DenoiserConfig { layers: 4, ..cfg.clone() }.init(&device).is_err());
    assert!(DenoiserConfig { heads: 5, ..cfg }.init(&device).is_err());
}

/// Records every map that passes, to check masking.
struct Record(Vec<(AttnSite, Tensor<4>)>);
impl AttentionController for Record {
    fn attention(&mut self, site: AttnSite, w: Tensor<4>) -> Tensor<4> {
        self.0.push((site, w.clone()));
        w
    }
}

#[test]
fn padding_never_receives_attention() {
    let device = Device::default();
    let cfg = tiny();
    let m = cfg.init(&device).unwrap();
    let z = Tensor::<4>::random([1, 12, 7, 32], Distribution::Normal(0.0, 1.0), &device);
    let c = Conditioning {
        text: Tensor::random([1, 10, 384], Distribution::Normal(0.0, 1.0), &device),
        text_lengths: vec![6],
        motion_lengths: vec![9],
    };
    let mut rec = Record(vec![]);
    m.forward(z, &[100], &c, &mut rec);
    assert_eq!(rec.0.len(), 9, "3 maps in each of 3 layers");
    for (site, w) in rec.0 {
        match site.kind {
            AttnKind::Cross => {
                let pad: f32 = w.clone().narrow(3, 6, 4).abs().max().into_scalar();
                assert_eq!(pad, 0.0, "text padding got attention");
                let rows: f32 = (w.sum_dim(3) - 1.0).abs().max().into_scalar();
                assert!(rows < 1e-5);
            }
            AttnKind::Temporal => {
                assert_eq!(w.dims(), [7, 4, 12, 12]);
                let pad: f32 = w.narrow(3, 9, 3).abs().max().into_scalar();
                assert_eq!(pad, 0.0, "frames past the motion got attention");
            }
            AttnKind::Skeletal => assert_eq!(w.dims(), [12, 4, 7, 7]),
        }
    }
}

#[test]
fn save_load_is_exact_and_bad_files_are_errors() {
    let device = Device::default();
    let cfg = tiny();
    let m = cfg.init(&device).unwrap();
    let bytes = m.to_bytes(&cfg).unwrap();
    let (back, cfg2) = Denoiser::load_bytes(&bytes, &device).unwrap();
    assert_eq!(cfg, cfg2);
    let z = Tensor::<4>::random([1, 4, 7, 32], Distribution::Normal(0.0, 1.0), &device);
    let c = cond(1, 5, 384, &device);
    let a = m.forward(z.clone(), &[3], &c, &mut NoControl).into_data();
    let b = back.forward(z, &[3], &c, &mut NoControl).into_data();
    assert_eq!(a, b, "bit-exact after a round trip");
    assert!(Denoiser::load_bytes(&bytes[..bytes.len() / 2], &device).is_err());
    assert!(Denoiser::load_bytes(b"SALADVAE\x01\0\0\0", &device).is_err());
    let v9 = crate::store::Kind { version: 9, ..super::store::KIND };
    let other = crate::store::save(&m, &v9, &cfg, burn::tensor::DType::F32).unwrap();
    assert!(Denoiser::load_bytes(&other, &device).unwrap_err().to_string().contains("version 9"));
    let legacy = crate::store::pack_legacy(&super::store::KIND, &cfg, &bytes);
    assert_eq!(Denoiser::load_bytes(&legacy, &device).unwrap().1, cfg, "the earlier container still loads");
}

#[test]
fn matmul_flops_match_the_reference_count() {
    // shared/PERFORMANCE.md: the official paper preset (CLIP features [77, 512]),
    // 49 × 7 tokens: 4.69 GFLOP a batch row, 3.19 GFLOP for two rows of 16 × 7.
    let official = DenoiserConfig { text_dim: 512, ..DenoiserConfig::paper() };
    let one = official.matmul_flops(49, 77) / 1e9;
    assert!((one - 4.69).abs() < 0.05, "{one} GFLOP");
    let short = 2.0 * official.matmul_flops(16, 77) / 1e9;
    assert!((short - 3.19).abs() < 0.05, "{short} GFLOP");
    // The web preset: a quarter of the width-squared terms.
    let web = DenoiserConfig::web().matmul_flops(49, 16) / 1e9;
    assert!(web < one / 3.0, "{web}");
}

/// The guidance halves side by side (native CPU only: rayon).
#[cfg(not(target_arch = "wasm32"))]
mod halves {
    use super::*;

    /// Watches the conditional half and notes the batch its cross maps come in.
    struct CondRows(Vec<usize>);
    impl AttentionController for CondRows {
        fn attention(&mut self, site: AttnSite, w: Tensor<4>) -> Tensor<4> {
            if site.kind == AttnKind::Cross {
                self.0.push(w.dims()[0]);
            }
            w
        }

        fn watched(&self) -> Watched {
            Watched::CondHalf
        }
    }

    #[test]
    fn guidance_halves_apart_equal_one_batch() {
        use crate::editing::HeatMap;
        let device = Device::default();
        let cfg = tiny();
        let m = cfg.init(&device).unwrap();
        let z = Tensor::<4>::random([4, 12, 7, 32], Distribution::Normal(0.0, 1.0), &device);
        let c = Conditioning {
            text: Tensor::random([4, 10, 384], Distribution::Normal(0.0, 1.0), &device),
            text_lengths: vec![2, 2, 7, 10],
            motion_lengths: vec![12, 9, 12, 9],
        };
        let t = [700, 700, 700, 700];
        // Two threads whatever the machine, so the halves do run apart.
        let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
        let (apart, one, heat_apart, heat_one) = pool.install(|| {
            let apart = m.forward(z.clone(), &t, &c, &mut NoControl);
            let mut heat = HeatMap::new(2);
            let apart_heat = m.forward(z.clone(), &t, &c, &mut heat);
            let mut whole = OneBatch(HeatMap::new(2));
            let one = m.forward(z.clone(), &t, &c, &mut whole);
            let d: f32 = (apart_heat - apart.clone()).abs().max().into_scalar();
            assert_eq!(d, 0.0, "recording the heat map changed the motion");
            let mut rows = CondRows(vec![]);
            m.forward(z.clone(), &t, &c, &mut rows);
            assert_eq!(rows.0, vec![2; 3], "the conditional half ran alone, 3 layers");
            (apart, one, heat.sum.unwrap(), whole.0.sum.unwrap())
        });
        let d: f32 = (apart - one).abs().max().into_scalar();
        let dh: f32 = (heat_apart.clone() - heat_one.clone()).abs().max().into_scalar();
        println!("halves apart against one batch: output {d:e}, heat map {dh:e}");
        assert!(d < 1e-5 && dh < 1e-5, "output {d}, heat map {dh}");
        assert_eq!(heat_apart.dims(), [2, 12 * 7, 10], "the conditional rows only");
    }

    #[test]
    fn an_edit_with_its_halves_apart_equals_the_whole_lockstep_batch() {
        use crate::editing::{CrossEdit, EditController, MirrorMode};
        let device = Device::default();
        let cfg = tiny();
        let m = cfg.init(&device).unwrap();
        let frames = 6;
        // [source uncond, edit uncond, source cond, edit cond]
        let z = Tensor::<4>::random([4, frames, 7, 32], Distribution::Normal(0.0, 1.0), &device);
        let c = Conditioning {
            text: Tensor::random([4, 5, 384], Distribution::Normal(0.0, 1.0), &device),
            text_lengths: vec![2, 2, 5, 4],
            motion_lengths: vec![frames; 4],
        };
        let t = [900; 4];
        let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
        for cross in [CrossEdit::Mirror { mode: MirrorMode::All }, CrossEdit::Reweight { tokens: vec![1], scale: 2.0 }]
        {
            let (apart, whole, heat) = pool.install(|| {
                let mut ctrl = EditController::new(cross.clone(), 0.5, 10, frames);
                let apart = m.forward(z.clone(), &t, &c, &mut ctrl);
                let mut whole = OneBatch(EditController::new(cross.clone(), 0.5, 10, frames));
                let one = m.forward(z.clone(), &t, &c, &mut whole);
                let [a, b] = [ctrl.heat[1].clone().unwrap(), whole.0.heat[1].clone().unwrap()];
                (apart, one, (a - b).abs().max().into_scalar::<f32>())
            });
            let d: f32 = (apart.clone() - whole).abs().max().into_scalar();
            assert!(d < 1e-5 && heat < 1e-5, "{cross:?}: output {d}, edit heat map {heat}");
            // The edit did act: its conditional row is not the plain forward's.
            let plain = m.forward(z.clone(), &t, &c, &mut NoControl);
            let moved: f32 = (apart.narrow(0, 3, 1) - plain.narrow(0, 3, 1)).abs().max().into_scalar();
            assert!(moved > 1e-4, "{cross:?} changed nothing");
        }
    }
}
