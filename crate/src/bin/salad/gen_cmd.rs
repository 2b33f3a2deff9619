//! Model commands: make a bundle with random weights, generate, edit.

use super::choices::{Backend, EditKind, MirrorPart, Preset};
use crate::error::{at, io, CliError};
use clap::{Args, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use salad::data::npy;
use salad::denoiser::DenoiserConfig;
use salad::pipeline::bundle::write_bundle;
use salad::pipeline::{Edit, EditRequest, GenerateRequest, Limits, Motion, Salad};
use salad::render::strip::{save_strip, StripOptions, StripRow};
use salad::text::weights::{convert_weights, MANIFEST_FILE, TOKENIZER_FILE, WEIGHTS_F16_FILE};
use salad::vae::{Vae, VaeConfig};
use salad::HUMANML3D;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[derive(Args)]
pub struct InitArgs {
    /// Output bundle folder.
    #[arg(long, default_value = "build/model-random")]
    pub out: PathBuf,
    #[arg(long, value_enum, default_value_t = Preset::Web)]
    pub preset: Preset,
    /// Dataset folder whose Mean.npy/Std.npy the bundle carries.
    #[arg(long, default_value = "data/mocap")]
    pub dataset: PathBuf,
    /// Folder with the float32 text encoder (scripts/text-encoder/setup.sh).
    #[arg(long, default_value = "build/text-encoder")]
    pub text_encoder: PathBuf,
    /// Seed of the random weights: the same seed gives the same bundle on every machine,
    /// so the browser tests' fixture is the same in every run.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

fn read(p: &Path) -> Result<Vec<u8>, CliError> {
    std::fs::read(p).map_err(io(p))
}

/// The text encoder's served files (half precision), converted once into `cache`.
pub fn text_files(src: &Path, cache: &Path) -> Result<BTreeMap<String, Vec<u8>>, CliError> {
    if !cache.join(MANIFEST_FILE).exists() {
        convert_weights(src, cache)?;
    }
    let mut files = BTreeMap::new();
    for n in [MANIFEST_FILE, WEIGHTS_F16_FILE, TOKENIZER_FILE] {
        files.insert(n.to_string(), read(&cache.join(n))?);
    }
    Ok(files)
}

pub fn init(a: InitArgs) -> Result<(), CliError> {
    let dev = burn::tensor::Device::flex();
    dev.seed(a.seed);
    let dcfg = DenoiserConfig::preset(a.preset.as_str())?;
    let vcfg = if a.preset == Preset::Paper { VaeConfig::paper() } else { VaeConfig::web() };
    let vae = Vae::new(&vcfg, &dev)?;
    let den = dcfg.init(&dev)?;
    let mut files = text_files(&a.text_encoder, &a.text_encoder.join("served"))?;
    files.insert("vae.safetensors".into(), vae.to_bytes()?);
    files.insert("denoiser.safetensors".into(), den.to_bytes(&dcfg)?);
    files.insert("Mean.npy".into(), read(&a.dataset.join("Mean.npy"))?);
    files.insert("Std.npy".into(), read(&a.dataset.join("Std.npy"))?);
    write_bundle(
        &a.out,
        files,
        &format!("untrained ({} preset, random weights)", a.preset.as_str()),
        Limits::default(),
    )?;
    println!("wrote an untrained {} bundle to {}", a.preset.as_str(), a.out.display());
    Ok(())
}

#[derive(Args)]
pub struct BundleArgs {
    /// Trained VAE weights (default: the shipped ones).
    #[arg(long, default_value = "weights/vae.safetensors")]
    pub vae: PathBuf,
    /// Trained denoiser weights (default: the shipped ones).
    #[arg(long, default_value = "weights/denoiser.safetensors")]
    pub denoiser: PathBuf,
    /// Folder with the Mean.npy/Std.npy the model was trained with (a dataset folder, or weights/).
    #[arg(long, default_value = "weights")]
    pub dataset: PathBuf,
    #[arg(long, default_value = "build/text-encoder")]
    pub text_encoder: PathBuf,
    #[arg(long, default_value = "web/model")]
    pub out: PathBuf,
    /// Store the VAE and denoiser parameters as float32 (default: float16).
    #[arg(long)]
    pub full_precision: bool,
    /// One line for the manifest (what was trained, how long).
    #[arg(long, default_value = "trained")]
    pub description: String,
}

/// A bundle from trained weights: the page's and the CLI's model folder.
pub fn bundle(a: BundleArgs) -> Result<(), CliError> {
    let dev = burn::tensor::Device::flex();
    let dtype = if a.full_precision { burn::tensor::DType::F32 } else { burn::tensor::DType::F16 };
    let vae = Vae::load_weights(&a.vae, &dev)?;
    let (den, dcfg) = salad::denoiser::Denoiser::load_bytes(&read(&a.denoiser)?, &dev).map_err(at(&a.denoiser))?;
    let mut files = text_files(&a.text_encoder, &a.text_encoder.join("served"))?;
    files.insert("vae.safetensors".into(), vae.to_bytes_as(dtype)?);
    files.insert("denoiser.safetensors".into(), den.to_bytes_as(&dcfg, dtype)?);
    files.insert("Mean.npy".into(), read(&a.dataset.join("Mean.npy"))?);
    files.insert("Std.npy".into(), read(&a.dataset.join("Std.npy"))?);
    let total: usize = files.values().map(Vec::len).sum();
    write_bundle(&a.out, files, &a.description, Limits::default())?;
    println!("wrote a {dtype:?} bundle of {:.1} MB to {}", total as f64 / 1e6, a.out.display());
    Ok(())
}

/// DDIM steps, guidance weight and seed: shared by every command that generates.
#[derive(Args)]
pub struct SamplingArgs {
    #[arg(long, default_value_t = 50)]
    pub steps: usize,
    #[arg(long, default_value_t = salad::pipeline::DEFAULT_GUIDANCE)]
    pub guidance: f64,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

#[derive(Args)]
pub struct GenArgs {
    /// What the motion should show, e.g. "a person waves with the right hand".
    #[arg(long)]
    pub prompt: Option<String>,
    /// Length in seconds (rounded down to a multiple of 4 frames at 20 fps).
    #[arg(long, conflicts_with = "frames")]
    pub seconds: Option<f64>,
    /// Length in frames at 20 fps (a multiple of 4).
    #[arg(long)]
    pub frames: Option<usize>,
    #[command(flatten)]
    pub sampling: SamplingArgs,
    /// Model bundle folder.
    #[arg(long, default_value = "web/model")]
    pub model: PathBuf,
    #[arg(long, value_enum, default_value_t = Backend::Flex)]
    pub backend: Backend,
    /// Keep the decoded motion as it is: no foot lock (planted feet may slide).
    #[arg(long)]
    pub no_foot_lock: bool,
    /// Output file: .json (joints and attention), .bvh, .glb (glTF: skin, animation, stick figure), .npy (HumanML3D features) or .png (a stick-figure strip).
    #[arg(long, short)]
    pub out: PathBuf,
}

impl GenArgs {
    fn request(&self) -> Result<GenerateRequest, CliError> {
        let frames = match (self.frames, self.seconds) {
            (Some(f), _) => f,
            (None, Some(s)) if s.is_finite() && s > 0.0 => ((s * 20.0) as usize) / 4 * 4,
            (None, Some(s)) => return Err(format!("seconds must be a positive number, got {s}").into()),
            (None, None) => 120,
        };
        let SamplingArgs { steps, guidance, seed } = self.sampling;
        let prompt = self.prompt.clone().ok_or("--prompt is needed: what the motion should show")?;
        Ok(GenerateRequest { prompt, frames, steps, guidance, seed })
    }
}

fn bar(steps: usize) -> ProgressBar {
    let b = ProgressBar::new(steps as u64);
    b.set_style(ProgressStyle::with_template("{bar:40} {pos}/{len} steps [{elapsed}<{eta}] {per_sec}").unwrap());
    b
}

/// Write a motion as JSON, BVH, glTF (.glb), .npy or a PNG strip, by the file's extension.
pub fn write_motion(path: &Path, m: &Motion) -> Result<(), CliError> {
    match path.extension().and_then(|e| e.to_str()) {
        Some("json") => std::fs::write(path, salad::pipeline::motion_json(m)).map_err(io(path)),
        Some("bvh") => std::fs::write(path, salad::bvh::write_bvh(&HUMANML3D, &m.poses(), m.fps)?).map_err(io(path)),
        Some("glb") => std::fs::write(path, salad::bvh::write_glb(&HUMANML3D, &m.poses(), m.fps)?).map_err(io(path)),
        Some("npy") => Ok(npy::write(path, &[m.frames, 263], &m.features)?),
        Some("png") => {
            let poses = m.poses();
            let row = StripRow {
                title: path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default(),
                frames: &poses,
            };
            Ok(save_strip(path, &[row], &HUMANML3D, &StripOptions::default())?)
        }
        _ => Err(format!(
            "{}: the output must end in .json, .bvh, .glb (glTF), .npy or .png (a stick-figure strip)",
            path.display()
        )
        .into()),
    }
}

fn load(a: &GenArgs) -> Result<Salad, CliError> {
    let mut s = Salad::load_dir(&a.model, &a.backend.device())?;
    s.foot_lock = !a.no_foot_lock;
    Ok(s)
}

#[derive(Args)]
pub struct GenerateArgs {
    #[command(flatten)]
    pub gen: GenArgs,
    /// A long motion from a timeline of prompts instead of --prompt: a JSON file
    /// `[{"prompt": "walk forward", "start": 0, "end": 6}, ...]` (seconds, back to back, up to 120 s).
    #[arg(long, conflicts_with_all = ["prompt", "seconds", "frames"])]
    pub timeline: Option<PathBuf>,
}

/// A timeline file: its segments, with the command line's sampling.
fn timeline(path: &Path, sampling: &SamplingArgs) -> Result<salad::pipeline::TimelineRequest, CliError> {
    let text = std::fs::read_to_string(path).map_err(io(path))?;
    let segments: Vec<salad::pipeline::Segment> = serde_json::from_str(&text).map_err(|e| {
        format!("{}: {e} (expected [{{\"prompt\": \"...\", \"start\": 0, \"end\": 6}}, ...])", path.display())
    })?;
    let SamplingArgs { steps, guidance, seed } = *sampling;
    Ok(salad::pipeline::TimelineRequest { segments, steps, guidance, seed })
}

pub fn generate(g: GenerateArgs) -> Result<(), CliError> {
    let a = g.gen;
    if let Some(path) = &g.timeline {
        let r = timeline(path, &a.sampling)?;
        let salad = load(&a)?;
        let windows = r.windows(&salad.limits)?;
        let b = bar(windows.len() * r.steps);
        let m = salad.generate_timeline(&r, &mut |i: usize, _: usize| {
            b.set_position(i as u64);
            true
        })?;
        b.finish_and_clear();
        write_motion(&a.out, &m)?;
        let joints = m.poses();
        for seg in r.segments.iter().skip(1) {
            let f = (seg.start * 20.0).round() as usize;
            let near = salad::evaluation::edits::jerk_near(&joints, f, 2, m.fps).unwrap_or(f64::NAN);
            println!("transition to {:?} at {:.1} s: jerk {near:.0} m/s^3", seg.prompt, seg.start);
        }
        let all = salad::evaluation::physics(&joints, &HUMANML3D, m.fps).jitter_m_s3;
        println!(
            "wrote {} ({} frames, {:.1} s, {} windows; jerk over the whole motion {all:.0} m/s^3)",
            a.out.display(),
            m.frames,
            m.frames as f64 / m.fps,
            windows.len()
        );
        return Ok(());
    }
    let req = a.request()?;
    let salad = load(&a)?;
    let b = bar(req.steps);
    let m = salad.generate(&req, &mut |i: usize, _: usize| {
        b.set_position(i as u64);
        true
    })?;
    b.finish_and_clear();
    write_motion(&a.out, &m)?;
    println!("wrote {} ({} frames, {:.1} s)", a.out.display(), m.frames, m.frames as f64 / m.fps);
    Ok(())
}

#[derive(Args)]
pub struct EditArgs {
    #[command(flatten)]
    pub source: GenArgs,
    #[arg(long, value_enum)]
    pub kind: EditKind,
    /// The edited prompt (word-swap, refine).
    #[arg(long)]
    pub target: Option<String>,
    /// Fraction of the steps that use the source's cross-attention (word-swap): τ = (1 − f)·T.
    #[arg(long, default_value_t = salad::pipeline::DEFAULT_SOURCE_FRACTION)]
    pub swap_fraction: f64,
    /// The word to re-weight.
    #[arg(long)]
    pub word: Option<String>,
    /// Re-weighting scale in [−3, 3].
    #[arg(long, default_value_t = 2.0, allow_negative_numbers = true)]
    pub scale: f64,
    /// Which limbs mirroring swaps.
    #[arg(long, value_enum, default_value_t = MirrorPart::All)]
    pub mirror: MirrorPart,
    /// Fraction of the steps with the source's self-attention injected.
    #[arg(long, default_value_t = 0.2)]
    pub self_attn_fraction: f64,
    /// Where to write the source motion as well (same formats as --out).
    #[arg(long)]
    pub source_out: Option<PathBuf>,
    /// Inpainting: frames of the source to keep, START-END[,START-END...] (20 fps).
    #[arg(long)]
    pub keep_frames: Option<String>,
    /// Inpainting: body parts of the source to keep over all frames, e.g. legs,root
    /// (root, left_leg, right_leg, spine, left_arm, right_arm, head, legs, arms, lower, upper).
    #[arg(long, value_delimiter = ',')]
    pub keep_parts: Vec<String>,
    /// The source motion, a .bvh (any rig build-dataset reads) or a .npy of
    /// features; without it the source is generated from --prompt. The attention
    /// edits invert it by DDIM under --prompt (which should describe it).
    #[arg(long = "source")]
    pub source_file: Option<PathBuf>,
    /// Inpainting: kept tokens (4 frames each) this close to a regenerated frame are blended into it.
    #[arg(long, default_value_t = 0)]
    pub blend_tokens: usize,
    /// Inpainting: run every step but the last this many more times, noised back up in
    /// between (RePaint's resampling; 0 to 4, each adds a pass of the steps).
    #[arg(long, default_value_t = 0)]
    pub resample: usize,
}

/// The geometric mirror of a source generated from --prompt (or read with --source).
fn reflect(a: &EditArgs, salad: &Salad) -> Result<(), CliError> {
    let e = |e: salad::pipeline::SaladError| e.to_string();
    let source = match &a.source_file {
        Some(path) => {
            let f = salad::data::convert::motion_file_features(path)?;
            let joints =
                salad::motion::recover_from_ric(&f, 22).iter().flatten().flatten().map(|&v| v as f32).collect();
            let attention = salad::pipeline::AttentionMap { words: vec![], parts: vec![], frames: 0, data: vec![] };
            Motion { fps: 20.0, frames: f.frames(), joints, features: f.data, attention }
        }
        None => salad.generate(&a.source.request()?, &mut |_: usize, _: usize| true).map_err(e)?,
    };
    let out = salad.reflect(&source).map_err(e)?;
    write_motion(&a.source.out, &out)?;
    if let Some(p) = &a.source_out {
        write_motion(p, &source)?;
    }
    println!("wrote {}", a.source.out.display());
    Ok(())
}

/// A user's motion file (`--source`): its latent, and the VAE's reconstruction of it
/// (the motion an edit starts from), cropped to a multiple of 4 frames, from the
/// shortest generation up to `longest` frames.
fn encoded_source(
    path: &std::path::Path,
    salad: &Salad,
    longest: usize,
) -> Result<(burn::tensor::Tensor<4>, Motion), CliError> {
    let e = |e: salad::pipeline::SaladError| e.to_string();
    let mut f = salad::data::convert::motion_file_features(path)?;
    let frames = f.frames() / 4 * 4;
    let shortest = salad.limits.min_frames;
    if frames < shortest || frames > longest {
        return Err(format!(
            "{}: {frames} frames at 20 fps; a source takes {shortest} to {longest} ({:.1} to {:.1} s)",
            path.display(),
            shortest as f64 / 20.0,
            longest as f64 / 20.0
        )
        .into());
    }
    f.data.truncate(frames * f.dim);
    let z = salad.encode(&f).map_err(e)?;
    let m = salad.finish(salad::pipeline::Latents {
        z: z.clone(),
        heat: burn::tensor::Tensor::zeros([frames / 4 * 7, 1], &salad.device()),
        tokens: salad.text.tokenizer().unconditional(),
    });
    Ok((z, m.map_err(e)?))
}

/// Inpainting: the source from a file or generated from --prompt, regenerated
/// under --target (or --prompt) outside the kept frames and parts.
fn inpaint(a: &EditArgs, salad: &Salad) -> Result<(), CliError> {
    use salad::evaluation::edits::{jerk_near, kept_frames_mm, kept_parts_mm};
    use salad::pipeline::inpaint::{parse_frame_ranges, parse_part, InpaintRequest, Keep};
    let e = |e: salad::pipeline::SaladError| e.to_string();
    let mut req = a.source.request()?;
    let (source_z, source) = match &a.source_file {
        Some(path) => {
            // Inpainting runs window after window past the denoiser's longest.
            let (z, m) = encoded_source(path, salad, salad.limits.max_long_frames)?;
            req.frames = m.frames;
            (z, m)
        }
        None => {
            let l = salad.run(salad.start_generate(&req).map_err(e)?, &mut |_: usize, _: usize| true).map_err(e)?;
            let l = l.into_iter().next().ok_or("no source motion")?;
            let z = l.z.clone();
            (z, salad.finish(l).map_err(e)?)
        }
    };
    let keep = Keep {
        frames: a.keep_frames.as_deref().map(parse_frame_ranges).transpose().map_err(e)?.unwrap_or_default(),
        parts: a.keep_parts.clone(),
        blend: a.blend_tokens,
        resample: a.resample,
    };
    let r = InpaintRequest {
        generate: GenerateRequest { prompt: a.target.clone().unwrap_or(req.prompt.clone()), ..req },
        keep: keep.clone(),
    };
    let b = bar(r.generate.steps);
    let out = salad
        .inpaint(source_z, &r, &mut |i: usize, n: usize| {
            b.set_length(n as u64);
            b.set_position(i as u64);
            true
        })
        .map_err(e)?;
    b.finish_and_clear();
    write_motion(&a.source.out, &out)?;
    if let Some(p) = &a.source_out {
        write_motion(p, &source)?;
    }
    let (sp, op) = (source.poses(), out.poses());
    let feats = |m: &Motion| salad::motion::Features { dim: 263, data: m.features.clone() };
    if let Some(mm) = kept_frames_mm(&feats(&source), &feats(&out), &keep.frames) {
        println!("kept frames: {mm:.1} mm from the source (joints in the root's frame)");
    }
    let parts: Vec<usize> =
        keep.parts.iter().map(|p| parse_part(p)).collect::<Result<Vec<_>, _>>().map_err(e)?.concat();
    if let Some(mm) = kept_parts_mm((&feats(&source), &sp), (&feats(&out), &op), &parts) {
        println!("kept parts: {mm:.1} mm from the source (joints in the root's frame, the root's path)");
    }
    let all = salad::evaluation::physics(&op, &HUMANML3D, out.fps).jitter_m_s3;
    for &[s, t] in &keep.frames {
        for seam in [s, t].into_iter().filter(|&f| f > 0 && f < out.frames) {
            let near = jerk_near(&op, seam, 2, out.fps).unwrap_or(f64::NAN);
            println!("seam at frame {seam}: jerk {near:.0} m/s^3 (whole motion {all:.0})");
        }
    }
    println!("wrote {}", a.source.out.display());
    Ok(())
}

pub fn edit(a: EditArgs) -> Result<(), CliError> {
    let kind = a.kind.to_possible_value().map(|v| v.get_name().to_string()).unwrap_or_default();
    let need = |o: &Option<String>, what: &str| o.clone().ok_or(format!("--kind {kind} needs --{what}"));
    let edit = match a.kind {
        EditKind::WordSwap => Edit::WordSwap { target: need(&a.target, "target")?, source_fraction: a.swap_fraction },
        EditKind::Refine => Edit::Refine { target: need(&a.target, "target")? },
        EditKind::Reweight => Edit::Reweight { word: need(&a.word, "word")?, scale: a.scale },
        EditKind::Mirror => Edit::Mirror { mode: a.mirror.as_str().to_string() },
        EditKind::Inpaint => return inpaint(&a, &load(&a.source)?),
        EditKind::Reflect => return reflect(&a, &load(&a.source)?),
    };
    let mut req = EditRequest { source: a.source.request()?, edit, self_attn_fraction: a.self_attn_fraction };
    let salad = load(&a.source)?;
    let b = bar(req.source.steps);
    let mut tick = |i: usize, _: usize| {
        b.set_position(i as u64);
        true
    };
    let mut inverted = None;
    let (src, edited) = match &a.source_file {
        None => salad.edit(&req, &mut tick)?,
        Some(path) => {
            // A capture of the user's: inverted under --prompt, which should describe it.
            let (z0, recon) = encoded_source(path, &salad, salad.limits.max_frames)?;
            req.source.frames = recon.frames;
            let noise = salad.invert(z0, &req.source.prompt, req.source.steps, &mut tick)?;
            let mut l = salad.run(salad.start_edit_from(&req, noise)?, &mut tick)?.into_iter();
            let (src, edited) = (salad.finish(l.next().expect("source"))?, salad.finish(l.next().expect("edit"))?);
            let feats = |m: &Motion| salad::motion::Features { dim: 263, data: m.features.clone() };
            let (mm, _) = salad::vae::mpjpe_mm(&feats(&src), &feats(&recon), 22);
            // After the bar: a hidden bar (no terminal) would swallow the line.
            inverted = Some(format!(
                "DDIM inversion: the source regenerated from its inverted noise is {mm:.1} mm (MPJPE) from the \
                 capture as the VAE encodes it, at guidance {} (lower guidance follows the capture closer)",
                req.source.guidance
            ));
            (src, edited)
        }
    };
    b.finish_and_clear();
    if let Some(line) = inverted {
        println!("{line}");
    }
    write_motion(&a.source.out, &edited)?;
    if let Some(p) = &a.source_out {
        write_motion(p, &src)?;
    }
    println!("wrote {}", a.source.out.display());
    Ok(())
}
