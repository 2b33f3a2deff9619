//! `salad`: the native command line — dataset building, training,
//! generation, editing and evaluation.

// The command line is native; a wasm32 build that compiles every target
// gets an empty program.
#![cfg_attr(target_arch = "wasm32", allow(unused))]

#[cfg(target_arch = "wasm32")]
fn main() {}

// burn's CPU backends allocate a buffer per op; glibc returns multi-MB ones to
// the kernel on free, so each op faulted its pages in again (README, "Benchmarks").
#[cfg(not(target_arch = "wasm32"))]
#[global_allocator]
static ALLOC: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[cfg(not(target_arch = "wasm32"))]
mod choices;
#[cfg(not(target_arch = "wasm32"))]
mod data_cmd;
#[cfg(not(target_arch = "wasm32"))]
mod edits_cmd;
#[cfg(not(target_arch = "wasm32"))]
mod error;
#[cfg(not(target_arch = "wasm32"))]
mod eval_cmd;
#[cfg(not(target_arch = "wasm32"))]
mod evaluate_cmd;
mod families_cmd;
#[cfg(not(target_arch = "wasm32"))]
mod gen_cmd;
#[cfg(not(target_arch = "wasm32"))]
mod train_cmd;

#[cfg(not(target_arch = "wasm32"))]
use clap::{Parser, Subcommand};
#[cfg(not(target_arch = "wasm32"))]
use std::process::ExitCode;

#[cfg(not(target_arch = "wasm32"))]
#[derive(Parser)]
#[command(name = "salad", version, about = "SALAD text-to-motion: data, training, generation, editing")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[cfg(not(target_arch = "wasm32"))]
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
    EvalVae(eval_cmd::EvalVaeArgs),
    /// Foot skating, floor penetration and jitter of real (and generated) motions of a split.
    EvalPhysics(eval_cmd::PhysicsArgs),
    /// Train the text-motion retrieval evaluator and label classifier on the training split.
    TrainEvaluator(evaluate_cmd::TrainEvalArgs),
    /// R-precision, FID, MM-Dist, Diversity, MultiModality, label accuracy and foot
    /// skating of real and generated motions of a split, with a guidance ablation.
    Evaluate(evaluate_cmd::EvaluateArgs),
    /// Train the denoiser on a dataset folder with a trained VAE.
    TrainDenoiser(train_cmd::DenoiserArgs),
    /// Pack trained VAE and denoiser weights (half precision) with the text encoder into a model bundle.
    Bundle(gen_cmd::BundleArgs),
    /// Generate a motion from a text prompt.
    Generate(gen_cmd::GenerateArgs),
    /// Generate a motion and an edit of it (word swap, refinement, re-weighting, mirroring).
    Edit(gen_cmd::EditArgs),
    /// The paraphrase test set: per action family, how often real clips and motions
    /// generated for its prompts pass its physical checks.
    Families(families_cmd::FamiliesArgs),
    /// The edit metrics: per edit case, what the edit keeps of its source, how far it
    /// moves toward its target text, and whether mirroring raised the other hand.
    EvalEdits(edits_cmd::EvalEditsArgs),
}

#[cfg(not(target_arch = "wasm32"))]
fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::BuildDataset(a) => data_cmd::build(a),
        Command::Strip(a) => data_cmd::strip(a),
        Command::ExportBvh(a) => data_cmd::export_bvh(a),
        Command::InitModel(a) => gen_cmd::init(a),
        Command::TrainVae(a) => train_cmd::vae(a),
        Command::TrainDenoiser(a) => train_cmd::denoiser(a),
        Command::EvalVae(a) => eval_cmd::eval_vae(a),
        Command::EvalPhysics(a) => eval_cmd::physics_cmd(a),
        Command::TrainEvaluator(a) => evaluate_cmd::train_evaluator(a),
        Command::Evaluate(a) => evaluate_cmd::evaluate(a),
        Command::Bundle(a) => gen_cmd::bundle(a),
        Command::Generate(a) => gen_cmd::generate(a),
        Command::Edit(a) => gen_cmd::edit(a),
        Command::Families(a) => families_cmd::families(a),
        Command::EvalEdits(a) => edits_cmd::eval_edits(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
