//! `salad`: the native command line — dataset building, training,
//! generation, editing and evaluation.

mod data_cmd;
mod gen_cmd;
mod train_cmd;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser)]
#[command(name = "salad", version, about = "SALAD text-to-motion: data, training, generation, editing")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Build a HumanML3D-format dataset folder from the shared motion capture.
    BuildDataset(data_cmd::BuildArgs),
    /// Render clips of a dataset folder (or BVH files) to a PNG stick-figure strip.
    Strip(data_cmd::StripArgs),
    /// Export a clip of a dataset folder as BVH.
    ExportBvh(data_cmd::ExportArgs),
    /// Write a model bundle with random weights (the page and CLI run on it before training).
    InitModel(gen_cmd::InitArgs),
    /// Train the VAE on a dataset folder.
    TrainVae(train_cmd::VaeArgs),
    /// Reconstruction MPJPE of a trained VAE on a split of a dataset folder.
    EvalVae(train_cmd::EvalVaeArgs),
    /// Train the denoiser on a dataset folder with a trained VAE.
    TrainDenoiser(train_cmd::DenoiserArgs),
    /// Generate a motion from a text prompt.
    Generate(gen_cmd::GenArgs),
    /// Generate a motion and an edit of it (word swap, refinement, re-weighting, mirroring).
    Edit(gen_cmd::EditArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::BuildDataset(a) => data_cmd::build(a),
        Command::Strip(a) => data_cmd::strip(a),
        Command::ExportBvh(a) => data_cmd::export_bvh(a),
        Command::InitModel(a) => gen_cmd::init(a),
        Command::TrainVae(a) => train_cmd::vae(a),
        Command::TrainDenoiser(a) => train_cmd::denoiser(a),
        Command::EvalVae(a) => train_cmd::eval_vae(a),
        Command::Generate(a) => gen_cmd::generate(a),
        Command::Edit(a) => gen_cmd::edit(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
