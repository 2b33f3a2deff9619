//! `eval-vae` (the VAE's reconstructions) and `eval-physics` (foot skating,
//! penetration, jitter of real and generated motion).

use super::choices::Split;
use crate::error::{io, CliError};
use clap::Args;
use salad::data::loader::load_split;
use salad::evaluation::metrics::fid;
use salad::evaluation::physics::{mean, physics, PhysicsStats};
use salad::evaluation::train::{argmax, classify_motions, embed_motions};
use salad::evaluation::Evaluator;
use salad::motion::smooth::smooth_features;
use salad::motion::{lock_feet, recover_from_ric, Features, Layout};
use salad::pipeline::{GenerateRequest, Salad};
use salad::HUMANML3D;
use std::path::PathBuf;

#[derive(Args)]
pub struct PhysicsArgs {
    #[arg(long, default_value = "data/mocap")]
    pub dataset: PathBuf,
    /// train, val or test.
    #[arg(long, value_enum, default_value_t = Split::Test)]
    pub split: Split,
    /// Also generate a motion for each clip's first caption and length with this bundle.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// At most this many clips (the first ones of the split).
    #[arg(long, default_value_t = 200)]
    pub max_clips: usize,
    #[command(flatten)]
    pub sampling: super::gen_cmd::SamplingArgs,
    /// Also rows for the features smoothed over time with these Gaussian σ (frames) before
    /// the foot lock: what such smoothing takes from real motion and gives generated motion.
    #[arg(long, value_delimiter = ',')]
    pub smooth: Vec<f64>,
    /// Write the table as JSON here too.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

fn row(name: &str, s: &PhysicsStats) -> String {
    format!(
        "| {name} | {:.3} | {:.3} | {:.2} | {:.1} | {:.1} | {} |",
        s.skating_m_s, s.skating_wide_m_s, s.contact_ratio, s.penetration_mm, s.jitter_m_s3, s.frames
    )
}

pub fn physics_cmd(a: PhysicsArgs) -> Result<(), CliError> {
    let set = load_split(&a.dataset, a.split.as_str(), 1)?;
    let clips: Vec<_> = set.clips.iter().take(a.max_clips).collect();
    let fps = 20.0;
    let stats = |f: &Features| physics(&recover_from_ric(f, 22), &HUMANML3D, fps);
    let real_each: Vec<PhysicsStats> = clips.iter().map(|c| stats(&c.features)).collect();
    let real = mean(&real_each);
    // The foot lock on real motion: how far it moves motion that needs none.
    let real_locked = mean(&clips.iter().map(|c| stats(&lock_feet(&HUMANML3D, &c.features))).collect::<Vec<_>>());
    let mut table = vec![
        "| motions | foot skating (m/s) | skating, 10 cm band | contact ratio | floor penetration (mm) | jitter (m/s³) | frames |".to_string(),
        "|---|---|---|---|---|---|---|".to_string(),
        row(&format!("real {} ({} clips)", a.split, clips.len()), &real),
        row(&format!("real {}, foot lock", a.split), &real_locked),
    ];
    for &sigma in &a.smooth {
        let each: Vec<_> = clips.iter().map(|c| smooth_features(&c.features, 22, sigma)).collect();
        let moved =
            clips.iter().zip(&each).map(|(c, s)| mean_distance_mm(&c.features, s)).sum::<f64>() / clips.len() as f64;
        let st = mean(&each.iter().map(stats).collect::<Vec<_>>());
        table.push(row(&format!("real {}, smoothed σ {sigma} (joints moved {moved:.1} mm)", a.split), &st));
    }
    let mut json = serde_json::json!({ "split": a.split.as_str(), "clips": clips.len(), "real": real, "real_foot_lock": real_locked });
    if let Some(dir) = &a.model {
        let mut s = Salad::load_dir(dir, &burn::tensor::Device::flex())?;
        // Both rows from the same generations: raw, and with the foot lock applied here.
        s.foot_lock = false;
        let bar = indicatif::ProgressBar::new(clips.len() as u64);
        let (mut gen, mut locked) = (Vec::new(), Vec::new());
        let mut smoothed: Vec<Vec<PhysicsStats>> = vec![Vec::new(); a.smooth.len()];

        for (i, c) in clips.iter().enumerate() {
            let frames = (c.features.frames().clamp(s.limits.min_frames, s.limits.max_frames) / 4) * 4;
            let prompt = c.captions.first().map(|l| l.caption.clone()).ok_or(format!("{} has no caption", c.name))?;
            let g = &a.sampling;
            let r = GenerateRequest { prompt, frames, steps: g.steps, guidance: g.guidance, seed: g.seed + i as u64 };
            let m = s.generate(&r, &mut |_: usize, _: usize| true).map_err(|e| format!("{}: {e}", c.name))?;
            gen.push(physics(&m.poses(), &HUMANML3D, fps));
            let raw = Features { dim: s.normalizer.dim(), data: m.features };
            for (k, &sigma) in a.smooth.iter().enumerate() {
                smoothed[k].push(stats(&lock_feet(&HUMANML3D, &smooth_features(&raw, 22, sigma))));
            }
            locked.push(stats(&lock_feet(&HUMANML3D, &raw)));
            bar.inc(1);
        }
        bar.finish_and_clear();
        // Which clips carry the locked skating: a per-clip mean lets a clip with few
        // contact frames, all of them fast, weigh as much as a long walk.
        let mut worst: Vec<usize> = (0..locked.len()).collect();
        worst.sort_by(|&x, &y| locked[y].skating_m_s.total_cmp(&locked[x].skating_m_s));
        let listed: Vec<String> = worst
            .iter()
            .take(8)
            .map(|&i| {
                format!(
                    "{} {:.2} m/s (contact ratio {:.2}; real {:.2})",
                    clips[i].name, locked[i].skating_m_s, locked[i].contact_ratio, real_each[i].skating_m_s
                )
            })
            .collect();
        println!("most skating with the foot lock: {}", listed.join(", "));
        let mut deepest: Vec<usize> = (0..locked.len()).collect();
        deepest.sort_by(|&x, &y| locked[y].penetration_mm.total_cmp(&locked[x].penetration_mm));
        let listed: Vec<String> = deepest
            .iter()
            .take(5)
            .filter(|&&i| locked[i].penetration_mm > 0.5)
            .map(|&i| {
                format!(
                    "{} {:.0} mm ({:?})",
                    clips[i].name,
                    locked[i].penetration_mm,
                    clips[i].captions.first().map(|l| l.caption.as_str()).unwrap_or("")
                )
            })
            .collect();
        println!("deepest below the floor with the foot lock: {}", listed.join(", "));
        let (g, l) = (mean(&gen), mean(&locked));
        table.push(row(&format!("generated ({})", dir.display()), &g));
        table.push(row("generated, foot lock (the default)", &l));
        for (k, sigma) in a.smooth.iter().enumerate() {
            table.push(row(&format!("generated, smoothed σ {sigma}, foot lock"), &mean(&smoothed[k])));
        }
        json["generated"] = serde_json::to_value(g).unwrap();
        json["generated_foot_lock"] = serde_json::to_value(l).unwrap();
        json["model"] = serde_json::json!(dir.display().to_string());
    }
    println!("{}", table.join("\n"));
    if let Some(p) = &a.out {
        std::fs::write(p, serde_json::to_vec_pretty(&json).unwrap()).map_err(io(p))?;
    }
    Ok(())
}

/// Mean distance (mm) between the joints of two feature sequences of one length, in
/// the world: unlike `vae::eval::mpjpe_mm` (pelvis-aligned), a moved root path counts.
fn mean_distance_mm(a: &Features, b: &Features) -> f64 {
    let (pa, pb) = (recover_from_ric(a, 22), recover_from_ric(b, 22));
    let (mut sum, mut n) = (0.0, 0usize);
    for (fa, fb) in pa.iter().zip(&pb) {
        for (ja, jb) in fa.iter().zip(fb) {
            sum += ((ja[0] - jb[0]).powi(2) + (ja[1] - jb[1]).powi(2) + (ja[2] - jb[2]).powi(2)).sqrt();
            n += 1;
        }
    }
    1000.0 * sum / n.max(1) as f64
}

#[derive(Args)]
pub struct EvalVaeArgs {
    #[arg(long, default_value = "data/mocap")]
    pub dataset: PathBuf,
    #[arg(long, default_value = "runs/vae-web/vae_best.safetensors")]
    pub vae: PathBuf,
    /// train, val or test.
    #[arg(long, value_enum, default_value_t = Split::Test)]
    pub split: Split,
    /// The evaluator whose motion codes give the reconstruction FID; "none" skips it.
    #[arg(long, default_value = "weights/evaluator.safetensors")]
    pub evaluator: PathBuf,
    /// Write the numbers as JSON here too.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// A VAE's reconstructions of one split (posterior mean, whole clips):
/// MPJPE (root-aligned, mm), FID between the real and the reconstructed
/// motions' evaluator codes (beside the real train-vs-split floor), and the
/// foot skating of both.
pub fn eval_vae(a: EvalVaeArgs) -> Result<(), CliError> {
    let device = burn::tensor::Device::flex();
    let vae = salad::vae::Vae::load_weights(&a.vae, &device)?;
    let evaluator = match a.evaluator.as_os_str() == "none" {
        true => None,
        false => {
            let bytes = std::fs::read(&a.evaluator).map_err(|e| {
                format!("{}: {e} (train one: salad train-evaluator; or --evaluator none)", a.evaluator.display())
            })?;
            Some(Evaluator::load_bytes(&bytes, &device)?)
        }
    };
    let data = load_split(&a.dataset, a.split.as_str(), 4)?;
    let clips: Vec<&salad::motion::Features> = data.clips.iter().map(|c| &c.features).collect();
    // Each clip is reconstructed once; MPJPE weights every pose equally (as `vae::validate`).
    let recon: Vec<salad::motion::Features> =
        clips.iter().map(|c| salad::vae::reconstruct(&vae, c, &data.normalizer)).collect::<Result<_, _>>()?;
    let (mut err, mut poses, mut local) = (0.0, 0, 0.0);
    // Per source (bn1, bn2, cmu; a mirror "M…" counts with its original) and per clip: where the error is.
    let (mut by_source, mut per_clip) = (std::collections::BTreeMap::<String, (f64, usize)>::new(), Vec::new());
    let labels = salad::data::loader::load_labels(&a.dataset).unwrap_or_default();
    let mut by_label = std::collections::BTreeMap::<String, (f64, usize)>::new();
    for ((c, r), clip) in clips.iter().zip(&recon).zip(&data.clips) {
        let (e, p) = salad::vae::eval::mpjpe_mm(r, c, 22);
        (err, poses) = (err + e * p as f64, poses + p);
        // With the real root channels (heading, velocity, height): the pose error alone, without
        // the drift of the integrated heading, which turns every joint about the root.
        let (mut with_root, root) = (r.clone(), Layout::new(22).root());
        for t in 0..r.frames() {
            with_root.row_mut(t)[root.clone()].copy_from_slice(&c.row(t)[root.clone()]);
        }
        local += salad::vae::eval::mpjpe_mm(&with_root, c, 22).0 * p as f64;
        let source = clip.name.trim_start_matches('M').split('_').next().unwrap_or("").to_string();
        let label = salad::data::loader::label_of(&labels, &clip.name).unwrap_or("?").to_string();
        for (group, key) in [(&mut by_source, source), (&mut by_label, label)] {
            let g = group.entry(key).or_default();
            (g.0, g.1) = (g.0 + e * p as f64, g.1 + p);
        }
        per_clip.push((e, clip.name.clone()));
    }
    let mpjpe_mm = err / poses.max(1) as f64;
    println!("{} split: {} clips, {poses} frames, reconstruction MPJPE {mpjpe_mm:.2} mm", a.split, clips.len());
    // Pose-weighted means of the per-group sums.
    let means = |m: std::collections::BTreeMap<String, (f64, usize)>| -> std::collections::BTreeMap<String, f64> {
        m.into_iter().map(|(k, (e, p))| (k, e / p.max(1) as f64)).collect()
    };
    let by_source = means(by_source);
    let mpjpe_real_root_mm = local / poses.max(1) as f64;
    println!("  with the real root trajectory and heading: {mpjpe_real_root_mm:.2} mm");
    println!("  by source: {}", by_source.iter().map(|(k, v)| format!("{k} {v:.1} mm")).collect::<Vec<_>>().join(", "));
    let by_label = means(by_label);
    println!("  by label: {}", by_label.iter().map(|(k, v)| format!("{k} {v:.1}")).collect::<Vec<_>>().join(", "));
    per_clip.sort_by(|x, y| y.0.total_cmp(&x.0));
    per_clip.truncate(10);
    println!(
        "  worst clips: {}",
        per_clip.iter().map(|(e, n)| format!("{n} {e:.0} mm")).collect::<Vec<_>>().join(", ")
    );
    let skating = |m: &[&salad::motion::Features]| {
        mean(&m.iter().map(|f| physics(&recover_from_ric(f, 22), &HUMANML3D, 20.0)).collect::<Vec<_>>())
    };
    let (real_phys, recon_phys) = (skating(&clips), skating(&recon.iter().collect::<Vec<_>>()));
    println!("foot skating: real {:.3} m/s, reconstructed {:.3} m/s", real_phys.skating_m_s, recon_phys.skating_m_s);
    let mut json = serde_json::json!({ "vae": a.vae.display().to_string(), "split": a.split.as_str(), "clips": clips.len(), "mpjpe_mm": mpjpe_mm,
        "mpjpe_real_root_mm": mpjpe_real_root_mm, "mpjpe_mm_by_source": by_source, "mpjpe_mm_by_label": by_label, "worst_clips_mm": per_clip,
        "skating_real_m_s": real_phys.skating_m_s, "skating_reconstructed_m_s": recon_phys.skating_m_s });
    if let Some((e, ecfg)) = &evaluator {
        // The evaluator reads clips of at least 40 frames, normalised by the dataset's statistics.
        let long: Vec<usize> = (0..clips.len()).filter(|&i| recon[i].frames() >= 40).collect();
        let norm = |f: &salad::motion::Features| data.normalizer.normalize(f).data;
        fn refs(fs: &[Vec<f32>]) -> Vec<&[f32]> {
            fs.iter().map(Vec::as_slice).collect()
        }
        let codes = |fs: &[Vec<f32>]| embed_motions(e, &refs(fs), ecfg.feature_dim, &device);
        // Real clips cut to the reconstruction's length (whole latent frames).
        let real_n: Vec<Vec<f32>> = long
            .iter()
            .map(|&i| {
                norm(&salad::motion::Features {
                    dim: clips[i].dim,
                    data: clips[i].data[..recon[i].data.len()].to_vec(),
                })
            })
            .collect();
        let rec_n: Vec<Vec<f32>> = long.iter().map(|&i| norm(&recon[i])).collect();
        let (real, rec) = (codes(&real_n), codes(&rec_n));
        let train = load_split(&a.dataset, "train", 40)?;
        let floor = codes(&train.clips.iter().map(|c| norm(&c.features)).collect::<Vec<_>>());
        let (f, floor) = (fid(&real, &rec)?, fid(&floor, &real)?);
        println!("reconstruction FID {f:.4} over {} clips (real train vs real {}: {floor:.4})", long.len(), a.split);
        // The classifier's view: a VAE that smooths a wave into a raise loses the label
        // before the denoiser is involved, so this bounds the generated label accuracy.
        let labels = salad::data::loader::load_labels(&a.dataset)?;
        let truth: Vec<Option<usize>> = long
            .iter()
            .map(|&i| {
                salad::data::loader::label_of(&labels, &data.clips[i].name)
                    .and_then(|l| ecfg.labels.iter().position(|k| k == l))
            })
            .collect();
        let classify = |fs: &[Vec<f32>]| classify_motions(e, &refs(fs), ecfg.feature_dim, &device);
        let (real_pred, rec_pred) = (classify(&real_n), classify(&rec_n));
        // Per label: [clips, real right, reconstructed right].
        let mut per_label = std::collections::BTreeMap::<&str, [usize; 3]>::new();
        for ((t, r), g) in truth.iter().zip(&real_pred).zip(&rec_pred) {
            if let Some(t) = *t {
                let c = per_label.entry(ecfg.labels[t].as_str()).or_default();
                *c = [c[0] + 1, c[1] + usize::from(argmax(r) == t), c[2] + usize::from(argmax(g) == t)];
            }
        }
        let n = per_label.values().fold([0usize; 3], |a, c| [a[0] + c[0], a[1] + c[1], a[2] + c[2]]);
        let acc = |k: usize| n[k] as f64 / n[0].max(1) as f64;
        println!("label accuracy over {} labelled clips: real {:.3}, reconstructed {:.3}", n[0], acc(1), acc(2));
        let lost: Vec<String> = per_label
            .iter()
            .filter(|(_, c)| c[2] + 2 <= c[1])
            .map(|(l, c)| format!("{l} {}/{} -> {}/{}", c[1], c[0], c[2], c[0]))
            .collect();
        if !lost.is_empty() {
            println!("  labels the reconstruction loses (real -> reconstructed right): {}", lost.join(", "));
        }
        json["label_accuracy_real"] = serde_json::json!(acc(1));
        json["label_accuracy_reconstructed"] = serde_json::json!(acc(2));
        json["label_counts_of_real_reconstructed"] = serde_json::json!(per_label);
        json["fid"] = serde_json::json!(f);
        json["fid_floor_train_vs_split"] = serde_json::json!(floor);
        json["evaluator"] = serde_json::json!(a.evaluator.display().to_string());
    }
    if let Some(p) = &a.out {
        std::fs::write(p, serde_json::to_vec_pretty(&json).unwrap()).map_err(io(p))?;
    }
    Ok(())
}
