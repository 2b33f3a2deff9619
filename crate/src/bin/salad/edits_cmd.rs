//! `eval-edits`: the edit metrics. For every case of `crate/data/edit_cases.toml`
//! and several seeds: how much of the source the edit keeps, how far it moves
//! toward its target text, and for mirroring whether the other hand rose and
//! how far the edit lies from the exact mirror; beside two references made
//! the same way: a fresh generation of the target prompt (same seed) and of
//! the source prompt with another seed.

use crate::error::{io, CliError};
use burn::tensor::Device;
use clap::Args;
use salad::evaluation::edit_cases::{cosine, parse_edit_cases, raised_other_hand, CaseEdit, BUILTIN_EDIT_CASES};
use salad::evaluation::edits::{kept_frames_mm, kept_parts_mm};
use salad::evaluation::train::{embed_motions, embed_sentences, sentence_table};
use salad::evaluation::Evaluator;
use salad::motion::Features;
use salad::pipeline::inpaint::{parse_part, InpaintRequest};
use salad::pipeline::{EditRequest, GenerateRequest, Motion, Salad};
use salad::text::TextEncoder;
use std::path::PathBuf;

#[derive(Args)]
pub struct EvalEditsArgs {
    /// The model bundle.
    #[arg(long, default_value = "web/model")]
    pub model: PathBuf,
    #[arg(long, default_value = "weights/evaluator.safetensors")]
    pub evaluator: PathBuf,
    /// Folder with the float32 text encoder (the evaluator's sentence embeddings).
    #[arg(long, default_value = "build/text-encoder")]
    pub text_encoder: PathBuf,
    /// An edit-cases file instead of the shipped crate/data/edit_cases.toml.
    #[arg(long)]
    pub cases: Option<PathBuf>,
    #[arg(long, default_value_t = 4)]
    pub seeds: u64,
    #[arg(long, default_value_t = 4.0)]
    pub seconds: f64,
    #[arg(long, default_value_t = 25)]
    pub steps: usize,
    #[arg(long, default_value_t = salad::pipeline::DEFAULT_GUIDANCE)]
    pub guidance: f64,
    /// Write the table as JSON here too.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// One case's means over seeds.
#[derive(Debug, Default, serde::Serialize)]
struct Row {
    name: String,
    /// Mean joint distance of what the edit keeps from the source: kept parts
    /// and frames (inpainting), the whole motion (attention edits).
    kept_mm: f64,
    /// The same distance for a generation of the source prompt with another seed.
    other_seed_mm: f64,
    /// Evaluator similarity to the target text: edit minus source.
    gain: f64,
    /// The same for a fresh generation of the target prompt (same seed).
    fresh_gain: f64,
    /// Mirroring: seeds whose edit raised the other hand, and mm from the exact mirror.
    raised: Option<(usize, usize)>,
    from_exact_mirror_mm: Option<f64>,
}

fn feats(m: &Motion) -> Features {
    Features { dim: 263, data: m.features.clone() }
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

pub fn eval_edits(a: EvalEditsArgs) -> Result<(), CliError> {
    if a.seeds == 0 {
        return Err("--seeds must be at least 1".into());
    }
    let text = match &a.cases {
        Some(p) => std::fs::read_to_string(p).map_err(io(p))?,
        None => BUILTIN_EDIT_CASES.to_string(),
    };
    let cases = parse_edit_cases(&text)?;
    let device = Device::flex();
    let (e, ecfg) = Evaluator::load_bytes(
        &std::fs::read(&a.evaluator)
            .map_err(|x| format!("{}: {x} (train one: salad train-evaluator)", a.evaluator.display()))?,
        &device,
    )?;
    let salad = Salad::load_dir(&a.model, &device).map_err(|x| x.to_string())?;
    let encoder = TextEncoder::from_dir(&a.text_encoder, &device).map_err(|x| x.to_string())?;
    let frames = ((a.seconds * 20.0 / 4.0).round() as usize) * 4;
    let targets: Vec<String> = cases.iter().map(|c| c.target.clone()).collect();
    let table = sentence_table(&encoder, &targets, 32, |_| {})?;
    let target_codes = embed_sentences(&e, &table, &(0..targets.len()).collect::<Vec<_>>(), &device);
    let code = |m: &Motion| {
        let x = salad.normalizer.normalize(&feats(m)).data;
        embed_motions(&e, &[x.as_slice()], ecfg.feature_dim, &device).remove(0)
    };
    let quiet = &mut |_: usize, _: usize| true;
    let mut rows = Vec::new();
    for (ci, c) in cases.iter().enumerate() {
        let (mut kept, mut other, mut gain, mut fresh, mut mirror_mm, mut raised) =
            (vec![], vec![], vec![], vec![], vec![], 0usize);
        for seed in 0..a.seeds {
            let r = GenerateRequest { prompt: c.prompt.clone(), frames, steps: a.steps, guidance: a.guidance, seed };
            let (source, edited) = match &c.edit {
                CaseEdit::Attention { edit, .. } => {
                    let req = EditRequest { source: r.clone(), edit: edit.clone(), self_attn_fraction: 0.2 };
                    salad.edit(&req, quiet)?
                }
                CaseEdit::Inpaint(keep) => {
                    let l = salad.run(salad.start_generate(&r)?, quiet)?.remove(0);
                    let z = l.z.clone();
                    let source = salad.finish(l)?;
                    let req = InpaintRequest {
                        generate: GenerateRequest { prompt: c.target.clone(), ..r.clone() },
                        keep: keep.clone(),
                    };
                    (source, salad.inpaint(z, &req, quiet)?)
                }
            };
            let another = salad.generate(&GenerateRequest { seed: seed + 1000, ..r.clone() }, quiet)?;
            let fresh_target = salad.generate(&GenerateRequest { prompt: c.target.clone(), ..r.clone() }, quiet)?;
            let distance = |m: &Motion| -> Result<f64, CliError> {
                Ok(match &c.edit {
                    CaseEdit::Attention { .. } => salad::vae::mpjpe_mm(&feats(&source), &feats(m), 22).0,
                    CaseEdit::Inpaint(keep) => {
                        let parts: Vec<usize> =
                            keep.parts.iter().map(|p| parse_part(p)).collect::<Result<Vec<_>, _>>()?.concat();
                        let mut d = vec![];
                        d.extend(kept_parts_mm((&feats(&source), &source.poses()), (&feats(m), &m.poses()), &parts));
                        d.extend(kept_frames_mm(&feats(&source), &feats(m), &keep.frames));
                        mean(&d)
                    }
                })
            };
            kept.push(distance(&edited)?);
            other.push(distance(&another)?);
            let sim = |m: &Motion| cosine(&code(m), &target_codes[ci]);
            let base = sim(&source);
            gain.push(sim(&edited) - base);
            fresh.push(sim(&fresh_target) - base);
            if let CaseEdit::Attention { raised: Some(first), .. } = &c.edit {
                raised += raised_other_hand(&source.poses(), &edited.poses(), *first) as usize;
                let exact = salad.reflect(&source)?;
                mirror_mm.push(salad::vae::mpjpe_mm(&feats(&exact), &feats(&edited), 22).0);
            }
        }
        let is_mirror = matches!(&c.edit, CaseEdit::Attention { raised: Some(_), .. });
        let row = Row {
            name: c.name.clone(),
            kept_mm: mean(&kept),
            other_seed_mm: mean(&other),
            gain: mean(&gain),
            fresh_gain: mean(&fresh),
            raised: is_mirror.then_some((raised, a.seeds as usize)),
            from_exact_mirror_mm: is_mirror.then(|| mean(&mirror_mm)),
        };
        println!("{}: kept {:.1} mm, gain {:+.3}", row.name, row.kept_mm, row.gain);
        rows.push(row);
    }
    let mut t = format!(
        "Edits of {} s, {} steps, guidance {}, {} seeds a case (means):\n\n\
         | case | kept from the source (mm) | another seed of the source prompt (mm) | toward the target: edit | a fresh generation of the target | mirroring: other hand raised, mm from the exact mirror |\n\
         |---|---|---|---|---|---|\n",
        frames as f64 / 20.0,
        a.steps,
        a.guidance,
        a.seeds
    );
    for r in &rows {
        let mirror = match (r.raised, r.from_exact_mirror_mm) {
            (Some((k, n)), Some(mm)) => format!("{k} of {n}, {mm:.0} mm"),
            _ => String::new(),
        };
        t.push_str(&format!(
            "| {} | {:.1} | {:.1} | {:+.3} | {:+.3} | {mirror} |\n",
            r.name, r.kept_mm, r.other_seed_mm, r.gain, r.fresh_gain
        ));
    }
    println!("\n{t}");
    if let Some(p) = &a.out {
        std::fs::write(p, serde_json::to_vec_pretty(&rows).unwrap()).map_err(io(p))?;
    }
    Ok(())
}
