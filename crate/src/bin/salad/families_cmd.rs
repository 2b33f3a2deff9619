//! `families`: the paraphrase test set's physical checks on the real clips of each
//! action family and on motions generated for its prompts.

use super::choices::Split;
use crate::error::{io, CliError};
use clap::Args;
use salad::data::loader::{label_of, load_labels, load_split};
use salad::evaluation::families::{measures, parse_families, Family, Measures, BUILTIN_FAMILIES};
use salad::motion::recover_from_ric;
use salad::pipeline::{GenerateRequest, Salad};
use salad::vae::reconstruct;
use std::path::PathBuf;

#[derive(Args)]
pub struct FamiliesArgs {
    #[arg(long, default_value = "data/mocap")]
    pub dataset: PathBuf,
    /// The split whose real clips are checked: train, val, test or all.
    #[arg(long, value_enum, default_value_t = Split::All)]
    pub split: Split,
    /// A families file instead of the shipped crate/data/families.toml.
    #[arg(long)]
    pub families: Option<PathBuf>,
    /// Also generate motions for every prompt with this bundle.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Seeds per prompt.
    #[arg(long, default_value_t = 2)]
    pub seeds: u64,
    /// Generated length in seconds; by default the median length of the
    /// family's real clips (as the standard evaluation generates at the
    /// ground-truth lengths), 6 s for a family without real clips.
    #[arg(long)]
    pub seconds: Option<f64>,
    #[arg(long, default_value_t = 25)]
    pub steps: usize,
    #[arg(long, default_value_t = salad::pipeline::DEFAULT_GUIDANCE)]
    pub guidance: f64,
    /// Also check the real clips as the bundle's VAE reconstructs them (posterior
    /// mean, no foot lock): a family the VAE cannot represent cannot be generated.
    #[arg(long, requires = "model")]
    pub reconstruct: bool,
    /// Print the real clips' distribution of each checked measure.
    #[arg(long)]
    pub distribution: bool,
    /// Write the table as JSON here too.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// The `q` quantile of sorted values.
fn pct(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

pub fn families(a: FamiliesArgs) -> Result<(), CliError> {
    let text = match &a.families {
        Some(p) => std::fs::read_to_string(p).map_err(io(p))?,
        None => BUILTIN_FAMILIES.to_string(),
    };
    let fams: Vec<Family> = parse_families(&text)?;
    let set = load_split(&a.dataset, a.split.as_str(), 1)?;
    let labels = load_labels(&a.dataset)?;
    let real: Vec<(String, String, Measures)> = set
        .clips
        .iter()
        .map(|c| {
            (
                c.name.clone(),
                label_of(&labels, &c.name).unwrap_or("").to_string(),
                measures(&recover_from_ric(&c.features, 22), 20.0),
            )
        })
        .collect();
    let mut model = match &a.model {
        Some(dir) => Some(Salad::load_dir(dir, &burn::tensor::Device::flex())?),
        None => None,
    };
    // Reconstructions of the real clips, in the same order as `real`.
    let recon: Option<Vec<Measures>> = match (&model, a.reconstruct) {
        (Some(s), true) => Some(
            set.clips
                .iter()
                .map(|c| {
                    let r = reconstruct(&s.vae, &c.features, &s.normalizer).map_err(|e| format!("{}: {e}", c.name))?;
                    Ok(measures(&recover_from_ric(&r, 22), 20.0))
                })
                .collect::<Result<_, CliError>>()?,
        ),
        _ => None,
    };
    let mut table = if recon.is_some() {
        vec![
            "| family | real clips | seconds | real pass | reconstructed pass | generated pass |".to_string(),
            "|---|---|---|---|---|---|".to_string(),
        ]
    } else {
        vec![
            "| family | real clips | seconds | real pass | generated pass |".to_string(),
            "|---|---|---|---|---|".to_string(),
        ]
    };
    let mut json = Vec::new();
    let (mut real_rates, mut recon_rates, mut gen_rates) = (Vec::new(), Vec::new(), Vec::new());
    for f in &fams {
        let idx: Vec<usize> = (0..real.len()).filter(|&i| f.contains(&real[i].0, &real[i].1)).collect();
        let mine: Vec<&(String, String, Measures)> = idx.iter().map(|&i| &real[i]).collect();
        let recon_rate = recon.as_ref().map(|r| {
            let pass = idx.iter().filter(|&&i| f.passes(&r[i])).count();
            if idx.is_empty() {
                f64::NAN
            } else {
                pass as f64 / idx.len() as f64
            }
        });
        if let Some(r) = recon_rate.filter(|r| r.is_finite()) {
            recon_rates.push(r);
        }
        let real_pass = mine.iter().filter(|(_, _, m)| f.passes(m)).count();
        let real_rate = if mine.is_empty() { f64::NAN } else { real_pass as f64 / mine.len() as f64 };
        if a.distribution {
            for c in &f.checks {
                let mut v: Vec<f64> = mine.iter().filter_map(|(_, _, m)| m.get(&c.measure)).collect();
                v.sort_by(f64::total_cmp);
                println!(
                    "{:20} {:22} p10 {:7.2} p25 {:7.2} p50 {:7.2} p90 {:7.2} (min {:?}, max {:?})",
                    f.name,
                    c.measure,
                    pct(&v, 0.1),
                    pct(&v, 0.25),
                    pct(&v, 0.5),
                    pct(&v, 0.9),
                    c.min,
                    c.max
                );
            }
            let failing: Vec<&str> =
                mine.iter().filter(|(_, _, m)| !f.passes(m)).map(|(n, _, _)| n.as_str()).take(6).collect();
            if !failing.is_empty() {
                println!("{:20} failing real clips: {}", f.name, failing.join(", "));
            }
        }
        let mut lengths: Vec<usize> = idx.iter().map(|&i| set.clips[i].features.frames()).collect();
        lengths.sort_unstable();
        let seconds =
            a.seconds.unwrap_or(if lengths.is_empty() { 6.0 } else { lengths[lengths.len() / 2] as f64 / 20.0 });
        let limits = salad::pipeline::Limits::default();
        let frames = (((seconds * 20.0).round() as usize / 4) * 4).clamp(limits.min_frames, limits.max_frames);
        let mut gen_cell = "-".to_string();
        let mut gen_rate = f64::NAN;
        if let Some(s) = model.as_mut() {
            let mut pass = 0;
            let mut n = 0;
            for (i, p) in f.prompts.iter().enumerate() {
                for seed in 0..a.seeds {
                    let r = GenerateRequest {
                        prompt: p.clone(),
                        frames,
                        steps: a.steps,
                        guidance: a.guidance,
                        seed: seed * 1000 + i as u64,
                    };
                    let m = s.generate(&r, &mut |_: usize, _: usize| true).map_err(|e| format!("{p:?}: {e}"))?;
                    pass += f.passes(&measures(&m.poses(), 20.0)) as usize;
                    n += 1;
                }
            }
            gen_rate = pass as f64 / n as f64;
            gen_cell = format!("{:.0} % ({pass}/{n})", 100.0 * gen_rate);
            gen_rates.push(gen_rate);
        }
        if !mine.is_empty() {
            real_rates.push(real_rate);
        }
        let pct_cell = |r: f64| if r.is_finite() { format!("{:.0} %", 100.0 * r) } else { "-".into() };
        let recon_cell = recon_rate.map(|r| format!(" {} |", pct_cell(r))).unwrap_or_default();
        table.push(format!(
            "| {} | {} | {:.1} | {} |{recon_cell} {gen_cell} |",
            f.name,
            mine.len(),
            frames as f64 / 20.0,
            pct_cell(real_rate)
        ));
        json.push(serde_json::json!({
            "family": f.name,
            "real_clips": mine.len(),
            "seconds": frames as f64 / 20.0,
            "real_pass": real_rate,
            "reconstructed_pass": recon_rate,
            "generated_pass": gen_rate,
        }));
    }
    let avg = |v: &[f64]| if v.is_empty() { f64::NAN } else { v.iter().sum::<f64>() / v.len() as f64 };
    let recon_mean = if recon.is_some() { format!(" {:.0} % |", 100.0 * avg(&recon_rates)) } else { String::new() };
    table.push(format!(
        "| mean over families | {} | | {:.0} % |{recon_mean} {} |",
        real.len(),
        100.0 * avg(&real_rates),
        if gen_rates.is_empty() { "-".into() } else { format!("{:.0} %", 100.0 * avg(&gen_rates)) }
    ));
    println!("{}", table.join("\n"));
    if let Some(p) = &a.out {
        std::fs::write(p, serde_json::to_vec_pretty(&json).unwrap()).map_err(io(p))?;
    }
    Ok(())
}
