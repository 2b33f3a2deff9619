//! Dataset commands: build, render strips, export BVH.

use super::choices::ViewArg;
use crate::error::{at, io, CliError};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use salad::data::captions::CaptionParts;
use salad::data::{builder, npy, sources};
use salad::motion::features::Features;
use salad::motion::recover_from_ric;
use salad::render::strip::{save_strip, StripOptions, StripRow, View};
use salad::HUMANML3D;
use std::path::PathBuf;

#[derive(Args)]
pub struct BuildArgs {
    /// The shared data folder (with bandai-namco/, cmu/ and hdm05/).
    #[arg(long, default_value = "../shared/data")]
    pub shared: PathBuf,
    /// Output dataset folder.
    #[arg(long, default_value = "data/mocap")]
    pub out: PathBuf,
    /// Only takes whose name contains this text (for quick checks).
    #[arg(long)]
    pub only: Option<String>,
    /// At most this many takes (after --only).
    #[arg(long)]
    pub limit: Option<usize>,
    /// Caption sentence parts to use instead of the shipped crate/data/captions.toml.
    #[arg(long)]
    pub captions: Option<PathBuf>,
}

pub fn build(a: BuildArgs) -> Result<(), CliError> {
    let mut clips = sources::all_clips(&a.shared)?;
    if let Some(f) = &a.only {
        clips.retain(|c| c.take.contains(f.as_str()));
    }
    if let Some(n) = a.limit {
        clips.truncate(n);
    }
    if clips.is_empty() {
        return Err("no takes selected".into());
    }
    let bar = ProgressBar::new(clips.len() as u64);
    bar.set_style(ProgressStyle::with_template("{bar:40} {pos}/{len} {msg} [{elapsed}<{eta}]").unwrap());
    let custom = match &a.captions {
        Some(p) => Some(CaptionParts::from_toml(&std::fs::read_to_string(p).map_err(io(p))?).map_err(at(p))?),
        None => None,
    };
    let parts = custom.as_ref().unwrap_or_else(|| CaptionParts::builtin());
    let summary = builder::build(&clips, &a.out, parts, |i, _, name| {
        bar.set_position(i as u64);
        bar.set_message(name.to_string());
    })?;
    bar.finish_and_clear();
    println!("dataset written to {}", a.out.display());
    print!("{summary}");
    Ok(())
}

#[derive(Args)]
pub struct StripArgs {
    /// Dataset folder holding new_joint_vecs/.
    #[arg(long, default_value = "data/mocap")]
    pub dataset: PathBuf,
    /// Clip names (from the dataset) to render, one row each.
    #[arg(long, value_delimiter = ',')]
    pub clips: Vec<String>,
    /// BVH files to render (converted onto the 22 joints first).
    #[arg(long, value_delimiter = ',')]
    pub bvh: Vec<PathBuf>,
    /// Frames shown per row.
    #[arg(long, default_value_t = 8)]
    pub panels: usize,
    #[arg(long, value_enum, default_value_t = ViewArg::Side)]
    pub view: ViewArg,
    #[arg(long, default_value = "strip.png")]
    pub out: PathBuf,
}

fn load_joints(dataset: &std::path::Path, name: &str) -> Result<Vec<Vec<[f64; 3]>>, CliError> {
    let a = npy::read(&dataset.join("new_joint_vecs").join(format!("{name}.npy")))?;
    let dim = *a.shape.last().unwrap_or(&0);
    Ok(recover_from_ric(&Features { dim, data: a.data }, HUMANML3D.num_joints()))
}

pub fn strip(a: StripArgs) -> Result<(), CliError> {
    let view = match a.view {
        ViewArg::Side => View::Side,
        ViewArg::Front => View::Front,
        ViewArg::ThreeQuarter => View::ThreeQuarter,
    };
    let mut motions = Vec::new();
    for name in &a.clips {
        motions.push((name.clone(), load_joints(&a.dataset, name)?));
    }
    for path in &a.bvh {
        let joints = salad::data::convert::user_bvh_joints(path)?;
        let canon = salad::motion::features::canonicalize(&HUMANML3D, &joints);
        motions.push((path.file_name().unwrap_or_default().to_string_lossy().into_owned(), canon));
    }
    if motions.is_empty() {
        return Err("nothing to render: give --clips or --bvh".into());
    }
    let rows: Vec<StripRow> = motions.iter().map(|(t, f)| StripRow { title: t.clone(), frames: f }).collect();
    let opts = StripOptions { panels: a.panels, view, ..StripOptions::default() };
    save_strip(&a.out, &rows, &HUMANML3D, &opts)?;
    println!("wrote {}", a.out.display());
    Ok(())
}

#[derive(Args)]
pub struct ExportArgs {
    #[arg(long, default_value = "data/mocap")]
    pub dataset: PathBuf,
    /// Clip name in the dataset.
    #[arg(long)]
    pub clip: String,
    #[arg(long)]
    pub out: PathBuf,
}

pub fn export_bvh(a: ExportArgs) -> Result<(), CliError> {
    let joints = load_joints(&a.dataset, &a.clip)?;
    let text = salad::bvh::write_bvh(&HUMANML3D, &joints, 20.0)?;
    std::fs::write(&a.out, text).map_err(io(&a.out))?;
    println!("wrote {} ({} frames)", a.out.display(), joints.len());
    Ok(())
}
