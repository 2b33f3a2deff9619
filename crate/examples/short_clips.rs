//! How the VAE reconstructs takes shorter than 2 s, the measurement behind the dataset
//! builder's padding: each HDM05 take under 40 feature frames reconstructed (a) as it is,
//! cropped to a multiple of 4 frames (as few as 4 latent tokens), and (b) padded to 40
//! frames with its own first and last pose, as `build-dataset` writes it, both scored
//! (root-aligned MPJPE, mm) on the take's own frames only.
//!
//! `cargo run --release --example short_clips -- VAE_WEIGHTS [DATASET] [SHARED_DATA]`

use salad::data::builder::{pad_short, MIN_FRAMES};
use salad::data::convert::convert_clip;
use salad::data::loader::load_normalizer;
use salad::data::sources::hdm05_clips;
use salad::motion::features::{process_file, FEET_THRESHOLD};
use salad::motion::Features;
use salad::vae::eval::mpjpe_mm;
use salad::vae::{reconstruct, Vae};
use salad::HUMANML3D;
use std::path::PathBuf;

fn crop(f: &Features, start: usize, n: usize) -> Features {
    Features { dim: f.dim, data: f.data[start * f.dim..(start + n) * f.dim].to_vec() }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let vae_path = PathBuf::from(args.first().ok_or("usage: short_clips VAE_WEIGHTS [DATASET] [SHARED_DATA]")?);
    let dataset = PathBuf::from(args.get(1).map_or("data/mocap", String::as_str));
    let shared = PathBuf::from(args.get(2).map_or("../shared/data", String::as_str));
    let device = burn::tensor::Device::flex();
    let vae = Vae::load_weights(&vae_path, &device)?;
    let norm = load_normalizer(&dataset)?;
    let (mut sum_a, mut sum_b, mut frames, mut takes) = (0.0, 0.0, 0usize, 0usize);
    let mut by_len = std::collections::BTreeMap::<usize, (f64, f64, usize)>::new();
    for clip in hdm05_clips(&shared.join("hdm05"))? {
        let joints = convert_clip(&clip)?;
        if joints.len() > MIN_FRAMES || joints.len() < 9 {
            continue;
        }
        let (raw, _) = process_file(&HUMANML3D, &joints, FEET_THRESHOLD)?;
        let n = raw.frames() / 4 * 4;
        let raw = crop(&raw, 0, n);
        // (a) As it is.
        let ra = reconstruct(&vae, &raw, &norm)?;
        let (ea, _) = mpjpe_mm(&ra, &raw, 22);
        // (b) Padded as the builder pads: the take's frames start after `before` held ones.
        let (padded, missing) = pad_short(&joints);
        let (pf, _) = process_file(&HUMANML3D, &padded, FEET_THRESHOLD)?;
        let rb = reconstruct(&vae, &pf, &norm)?;
        let before = missing / 2;
        let (eb, _) = mpjpe_mm(&crop(&rb, before, n), &crop(&pf, before, n), 22);
        sum_a += ea * n as f64;
        sum_b += eb * n as f64;
        frames += n;
        takes += 1;
        let e = by_len.entry(n / 4).or_default();
        *e = (e.0 + ea * n as f64, e.1 + eb * n as f64, e.2 + n);
    }
    println!("{takes} HDM05 takes under {MIN_FRAMES} frames, {frames} frames, VAE {}", vae_path.display());
    println!("| latent tokens | frames | as it is (mm) | padded to 2 s (mm) |\n|---|---|---|---|");
    for (t, (a, b, n)) in &by_len {
        println!("| {t} | {n} | {:.1} | {:.1} |", a / *n as f64, b / *n as f64);
    }
    println!("| all | {frames} | {:.1} | {:.1} |", sum_a / frames as f64, sum_b / frames as f64);
    Ok(())
}
