//! Evaluation commands that need no learned evaluator.

use clap::Args;
use salad::data::loader::load_split;
use salad::evaluation::physics::{mean, physics, PhysicsStats};
use salad::motion::recover_from_ric;
use salad::pipeline::{GenerateRequest, Salad};
use salad::HUMANML3D;
use std::path::PathBuf;

#[derive(Args)]
pub struct PhysicsArgs {
    #[arg(long, default_value = "data/mocap")]
    pub dataset: PathBuf,
    /// train, val or test.
    #[arg(long, default_value = "test")]
    pub split: String,
    /// Also generate a motion for each clip's first caption and length with this bundle.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// At most this many clips (the first ones of the split).
    #[arg(long, default_value_t = 200)]
    pub max_clips: usize,
    #[command(flatten)]
    pub sampling: super::gen_cmd::SamplingArgs,
    /// Write the table as JSON here too.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

fn row(name: &str, s: &PhysicsStats) -> String {
    format!(
        "| {name} | {:.3} | {:.2} | {:.1} | {:.1} | {} |",
        s.skating_m_s, s.contact_ratio, s.penetration_mm, s.jitter_m_s3, s.frames
    )
}

pub fn physics_cmd(a: PhysicsArgs) -> Result<(), String> {
    let set = load_split(&a.dataset, &a.split, 1)?;
    let clips: Vec<_> = set.clips.iter().take(a.max_clips).collect();
    let fps = 20.0;
    let real: Vec<PhysicsStats> = clips.iter().map(|c| physics(&recover_from_ric(&c.features, 22), &HUMANML3D, fps)).collect();
    let real = mean(&real);
    let mut table = vec![
        "| motions | foot skating (m/s) | contact ratio | floor penetration (mm) | jitter (m/s³) | frames |".to_string(),
        "|---|---|---|---|---|---|".to_string(),
        row(&format!("real {} ({} clips)", a.split, clips.len()), &real),
    ];
    let mut json = serde_json::json!({ "split": a.split, "clips": clips.len(), "real": real });
    if let Some(dir) = &a.model {
        let s = Salad::load_dir(dir, &burn::tensor::Device::flex()).map_err(|e| e.to_string())?;
        let bar = indicatif::ProgressBar::new(clips.len() as u64);
        let mut gen = Vec::new();
        for (i, c) in clips.iter().enumerate() {
            let frames = (c.features.frames().clamp(s.limits.min_frames, s.limits.max_frames) / 4) * 4;
            let prompt = c.captions.first().map(|l| l.caption.clone()).ok_or(format!("{} has no caption", c.name))?;
            let g = &a.sampling;
            let r = GenerateRequest { prompt, frames, steps: g.steps, guidance: g.guidance, seed: g.seed + i as u64 };
            let m = s.generate(&r, &mut |_: usize, _: usize| true).map_err(|e| format!("{}: {e}", c.name))?;
            gen.push(physics(&m.poses(), &HUMANML3D, fps));
            bar.inc(1);
        }
        bar.finish_and_clear();
        let g = mean(&gen);
        table.push(row(&format!("generated ({})", dir.display()), &g));
        json["generated"] = serde_json::to_value(g).unwrap();
        json["model"] = serde_json::json!(dir.display().to_string());
    }
    println!("{}", table.join("\n"));
    if let Some(p) = &a.out {
        std::fs::write(p, serde_json::to_vec_pretty(&json).unwrap()).map_err(|e| format!("{}: {e}", p.display()))?;
    }
    Ok(())
}
