//! `train-evaluator` and `evaluate`: the project's text-motion evaluator and
//! the paper's metrics on the held-out split, for real and generated motion.

use super::choices::{Backend, Split as SplitArg};
use crate::error::{io, CliError};
use burn::tensor::Device;
use clap::Args;
use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};
use salad::data::loader::{label_of, load_labels, load_split, Clip, Dataset};
use salad::evaluation::metrics::{diversity, fid, mean_interval, mm_dist, multimodality, r_precision};
use salad::evaluation::physics::{mean, physics};
use salad::evaluation::train::{
    argmax, classify_motions, embed_motions, embed_sentences, sentence_table, train, EvalClip, EvaluatorTrainConfig,
};
use salad::evaluation::{Evaluator, EvaluatorConfig};
use salad::motion::normalize::Normalizer;
use salad::motion::{lock_feet, recover_from_ric, Features};
use salad::pipeline::{GenerateRequest, Salad};
use salad::text::TextEncoder;
use salad::training::{Progress, Run};
use salad::HUMANML3D;
use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::{Path, PathBuf};

#[derive(Args)]
pub struct TrainEvalArgs {
    #[arg(long, default_value = "data/mocap")]
    pub dataset: PathBuf,
    /// Folder with the float32 text encoder (scripts/text-encoder/setup.sh).
    #[arg(long, default_value = "build/text-encoder")]
    pub text_encoder: PathBuf,
    #[arg(long, default_value = "runs/evaluator")]
    pub out: PathBuf,
    #[arg(long, default_value_t = 2000)]
    pub steps: usize,
    #[arg(long, default_value_t = 64)]
    pub batch: usize,
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    #[arg(long, default_value_t = 5.0)]
    pub checkpoint_minutes: f64,
    /// Continue from the run folder's last checkpoint.
    #[arg(long)]
    pub resume: bool,
    /// Where the evaluator trains (the caption embeddings are made on the CPU first).
    #[arg(long, value_enum, default_value_t = Backend::Flex)]
    pub backend: Backend,
}

/// Captions and their sentence embeddings, one row per distinct caption.
struct Sentences {
    table: Vec<Vec<f32>>,
    row: HashMap<String, usize>,
}

fn sentences(encoder: &TextEncoder, clips: &[&Clip]) -> Result<Sentences, CliError> {
    let set: BTreeSet<&str> = clips.iter().flat_map(|c| c.captions.iter().map(|l| l.caption.as_str())).collect();
    let caps: Vec<String> = set.into_iter().map(str::to_string).collect();
    let bar = indicatif::ProgressBar::new(caps.len() as u64);
    let table = sentence_table(encoder, &caps, 64, |n| bar.set_position(n as u64))?;
    bar.finish_and_clear();
    Ok(Sentences { row: caps.into_iter().enumerate().map(|(i, c)| (c, i)).collect(), table })
}

fn eval_clips(set: &Dataset, s: &Sentences, labels: &HashMap<String, String>, classes: &[String]) -> Vec<EvalClip> {
    set.clips
        .iter()
        .map(|c| EvalClip {
            name: c.name.clone(),
            features: set.normalizer.normalize(&c.features).data,
            frames: c.features.frames(),
            sentences: c.captions.iter().map(|l| s.row[&l.caption]).collect(),
            label: label_of(labels, &c.name).and_then(|l| classes.iter().position(|k| k == l)),
        })
        .collect()
}

pub fn train_evaluator(a: TrainEvalArgs) -> Result<(), CliError> {
    let (train_set, val_set) = (load_split(&a.dataset, "train", 40)?, load_split(&a.dataset, "val", 40)?);
    let labels = load_labels(&a.dataset)?;
    // Bandai Namco's content labels; CMU takes carry free descriptions, not classes.
    let classes: Vec<String> = train_set
        .clips
        .iter()
        .filter_map(|c| label_of(&labels, &c.name))
        .filter(|l| !l.starts_with("cmu:"))
        .map(str::to_string)
        .collect::<BTreeSet<_>>()
        .into_iter()
        .collect();
    let device = Device::flex();
    let encoder = TextEncoder::from_dir(&a.text_encoder, &device)?;
    println!("embedding the captions of {} train and {} val clips", train_set.clips.len(), val_set.clips.len());
    let s = sentences(&encoder, &train_set.clips.iter().chain(&val_set.clips).collect::<Vec<_>>())?;
    let (train_clips, val_clips) =
        (eval_clips(&train_set, &s, &labels, &classes), eval_clips(&val_set, &s, &labels, &classes));
    let cfg = EvaluatorTrainConfig {
        steps: a.steps,
        batch_size: a.batch,
        seed: a.seed,
        checkpoint_minutes: a.checkpoint_minutes,
        ..EvaluatorTrainConfig::new(EvaluatorConfig {
            text_dim: encoder.hidden_size(),
            ..EvaluatorConfig::new(classes.clone())
        })
    };
    std::fs::create_dir_all(&a.out).map_err(io(&a.out))?;
    let cfg_path = a.out.join("train_config.json");
    std::fs::write(&cfg_path, serde_json::to_vec_pretty(&cfg).unwrap()).map_err(io(&cfg_path))?;
    println!("training the evaluator ({} labels: {}) for {} steps", classes.len(), classes.join(", "), a.steps);
    let run = Run::new(&a.out).resume(a.resume).observer(Progress::new(a.steps));
    let best = train(&a.backend.device().autodiff(), &cfg, &train_clips, &val_clips, &s.table, run)?;
    println!(
        "best validation: R-precision top-1 {:.3}, top-3 {:.3}, label accuracy {:.3}",
        best.r_precision_top1, best.r_precision_top3, best.label_accuracy
    );
    println!("wrote {}", a.out.join("evaluator.safetensors").display());
    Ok(())
}

#[derive(Args)]
pub struct EvaluateArgs {
    #[arg(long, default_value = "data/mocap")]
    pub dataset: PathBuf,
    /// The model bundle to evaluate.
    #[arg(long, default_value = "web/model")]
    pub model: PathBuf,
    /// The evaluator (`train-evaluator` writes OUT/evaluator.safetensors; the one used for the
    /// model card is shipped in weights/).
    #[arg(long, default_value = "weights/evaluator.safetensors")]
    pub evaluator: PathBuf,
    #[arg(long, default_value = "build/text-encoder")]
    pub text_encoder: PathBuf,
    #[arg(long, value_enum, default_value_t = SplitArg::Test)]
    pub split: SplitArg,
    /// At most this many clips of the split, drawn evenly (0: all).
    #[arg(long, default_value_t = 0)]
    pub max_clips: usize,
    /// Generation repeats (seeds) for the mean ± 95 % interval.
    #[arg(long, default_value_t = 3)]
    pub repeats: usize,
    #[arg(long, default_value_t = 50)]
    pub steps: usize,
    #[arg(long, default_value_t = salad::pipeline::DEFAULT_GUIDANCE)]
    pub guidance: f64,
    /// Guidance weights of the ablation rows (one repeat each); empty: none.
    #[arg(long, default_value = "1.5,2.5,5.5,7.5,9.5")]
    pub ablation: String,
    /// MultiModality: this many prompts, each generated `mm_repeats` times.
    #[arg(long, default_value_t = 32)]
    pub mm_prompts: usize,
    #[arg(long, default_value_t = 10)]
    pub mm_repeats: usize,
    /// Motions generated per batched denoiser call.
    #[arg(long, default_value_t = 32)]
    pub batch: usize,
    /// Score the generated motions as decoded, without the foot lock (by
    /// default both are scored, the lock in the main rows).
    #[arg(long)]
    pub no_foot_lock: bool,
    /// Write the table (Markdown) and the numbers (JSON) here.
    #[arg(long, default_value = "runs/evaluation")]
    pub out: PathBuf,
}

/// One row of the table: every metric of one set of motions.
#[derive(Debug, Clone, serde::Serialize)]
struct Row {
    r_precision: Vec<f64>,
    fid: f64,
    mm_dist: f64,
    diversity: f64,
    label_accuracy: f64,
    /// Confusion counts [true label][predicted label], in the classifier's order.
    confusion: Vec<Vec<usize>>,
    skating_m_s: f64,
    /// Skating over the 10 cm band, which the foot lock's 5 cm line does not decide.
    skating_wide_m_s: f64,
}

/// The split's clips, its chosen captions (one per clip for a repeat) and their text codes.
struct Split<'a> {
    clips: Vec<&'a Clip>,
    /// The classifier's content labels.
    names: Vec<String>,
    labels: Vec<Option<usize>>,
    real: Vec<Vec<f32>>,
}

#[allow(clippy::too_many_arguments)] // one metrics row: the motions and every reference they are scored against
fn row(
    e: &Evaluator,
    motions: &[Vec<f32>],
    joints: &[Vec<Vec<[f64; 3]>>],
    text: &[Vec<f32>],
    split: &Split,
    fid_against: &[Vec<f32>],
    seed: u64,
    dim: usize,
    device: &Device,
) -> Result<Row, CliError> {
    let refs: Vec<&[f32]> = motions.iter().map(Vec::as_slice).collect();
    let codes = embed_motions(e, &refs, dim, device);
    let logits = classify_motions(e, &refs, dim, device);
    let labelled: Vec<(usize, &Vec<f32>)> =
        split.labels.iter().zip(&logits).filter_map(|(l, g)| l.map(|l| (l, g))).collect();
    let mut confusion = vec![vec![0usize; split.names.len()]; split.names.len()];
    for (l, g) in &labelled {
        confusion[*l][argmax(g)] += 1;
    }
    let right: usize = (0..confusion.len()).map(|k| confusion[k][k]).sum();
    let physical = mean(&joints.iter().map(|j| physics(j, &HUMANML3D, 20.0)).collect::<Vec<_>>());
    Ok(Row {
        r_precision: r_precision(&codes, text, 32, 3, seed),
        fid: fid(&codes, fid_against)?,
        mm_dist: mm_dist(&codes, text),
        diversity: diversity(&codes, 300.min(codes.len() * (codes.len() - 1) / 2).max(1), seed),
        label_accuracy: right as f64 / labelled.len().max(1) as f64,
        confusion,
        skating_m_s: physical.skating_m_s,
        skating_wide_m_s: physical.skating_wide_m_s,
    })
}

/// Motions as the evaluator and the physics read them: normalised features and joints.
type Views = (Vec<Vec<f32>>, Vec<Vec<Vec<[f64; 3]>>>);

/// Generate one motion per request (batched, sorted by length), in order,
/// without the foot lock: the raw features, denormalised.
fn generate(
    s: &Salad,
    rs: &[GenerateRequest],
    batch: usize,
    bar: &indicatif::ProgressBar,
) -> Result<Vec<Features>, CliError> {
    let mut order: Vec<usize> = (0..rs.len()).collect();
    order.sort_by_key(|&i| rs[i].frames);
    let mut out = vec![Features { dim: s.normalizer.dim(), data: Vec::new() }; rs.len()];
    for chunk in order.chunks(batch.max(1)) {
        let reqs: Vec<GenerateRequest> = chunk.iter().map(|&i| rs[i].clone()).collect();
        let ms = s.generate_batch(&reqs, &mut |_: usize, _: usize| true)?;
        for (&i, m) in chunk.iter().zip(ms) {
            out[i].data = m.features;
            bar.inc(1);
        }
    }
    Ok(out)
}

/// The views of motions, with or without the foot lock: normalised by the
/// dataset's statistics, as the real motions are (the model's own may be
/// those of an older build of the dataset).
fn views(norm: &Normalizer, motions: &[Features], foot_lock: bool) -> Views {
    motions
        .iter()
        .map(|f| {
            let f = if foot_lock { lock_feet(&HUMANML3D, f) } else { f.clone() };
            (norm.normalize(&f).data, recover_from_ric(&f, 22))
        })
        .unzip()
}

fn fmt(name: &str, rows: &[&Row]) -> String {
    let iv = |f: &dyn Fn(&Row) -> f64| {
        let (m, h) = mean_interval(&rows.iter().map(|r| f(r)).collect::<Vec<_>>());
        if rows.len() > 1 {
            format!("{m:.3} ± {h:.3}")
        } else {
            format!("{m:.3}")
        }
    };
    format!(
        "| {name} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
        iv(&|r| r.r_precision[0]),
        iv(&|r| r.r_precision[1]),
        iv(&|r| r.r_precision[2]),
        iv(&|r| r.fid),
        iv(&|r| r.mm_dist),
        iv(&|r| r.diversity),
        iv(&|r| r.label_accuracy),
        iv(&|r| r.skating_m_s),
        iv(&|r| r.skating_wide_m_s)
    )
}

pub fn evaluate(a: EvaluateArgs) -> Result<(), CliError> {
    if a.repeats == 0 {
        return Err("--repeats must be at least 1 (the real rows come with every run)".into());
    }
    let device = Device::flex();
    let (e, ecfg) = Evaluator::load_bytes(
        &std::fs::read(&a.evaluator)
            .map_err(|x| format!("{}: {x} (train one: salad train-evaluator)", a.evaluator.display()))?,
        &device,
    )?;
    let mut s = Salad::load_dir(&a.model, &device).map_err(|x| x.to_string())?;
    s.foot_lock = false; // applied here, so that one generation gives both rows
    let lock = !a.no_foot_lock;
    let encoder = TextEncoder::from_dir(&a.text_encoder, &device).map_err(|x| x.to_string())?;
    let (set, train_set) = (load_split(&a.dataset, a.split.as_str(), 40)?, load_split(&a.dataset, "train", 40)?);
    let drift = s.normalizer.std.iter().zip(&set.normalizer.std).map(|(m, d)| (m / d - 1.0).abs()).fold(0.0, f32::max);
    if drift > 1e-4 {
        println!("note: the model's feature statistics differ from the dataset's (std up to {:.1} %): the dataset was built by another version; the evaluator reads every motion with the dataset's", 100.0 * drift);
    }
    let labels = load_labels(&a.dataset)?;
    let dim = ecfg.feature_dim;
    let n = set.clips.len();
    let keep = if a.max_clips == 0 || a.max_clips >= n { n } else { a.max_clips };
    let clips: Vec<&Clip> = (0..keep).map(|i| &set.clips[i * n / keep]).collect();
    let split = Split {
        labels: clips
            .iter()
            .map(|c| label_of(&labels, &c.name).and_then(|l| ecfg.labels.iter().position(|k| k == l)))
            .collect(),
        real: clips.iter().map(|c| set.normalizer.normalize(&c.features).data).collect(),
        clips,
        names: ecfg.labels.clone(),
    };
    println!(
        "{} clips of {} ({} with a classifier label); embedding their captions",
        keep,
        a.split,
        split.labels.iter().flatten().count()
    );
    let sents = sentences(&encoder, &split.clips)?;
    // Captions chosen per repeat (the same for real and generated rows).
    let captions = |rep: usize| -> Vec<&str> {
        let mut rng = ChaCha8Rng::seed_from_u64(1000 + rep as u64);
        split.clips.iter().map(|c| c.captions[rng.random_range(0..c.captions.len())].caption.as_str()).collect()
    };
    let text_codes = |caps: &[&str]| {
        embed_sentences(&e, &sents.table, &caps.iter().map(|c| sents.row[*c]).collect::<Vec<_>>(), &device)
    };
    let real_joints: Vec<_> = split.clips.iter().map(|c| recover_from_ric(&c.features, 22)).collect();
    let train_codes = embed_motions(
        &e,
        &train_set
            .clips
            .iter()
            .map(|c| set.normalizer.normalize(&c.features).data)
            .collect::<Vec<_>>()
            .iter()
            .map(Vec::as_slice)
            .collect::<Vec<_>>(),
        dim,
        &device,
    );
    let real_codes = embed_motions(&e, &split.real.iter().map(Vec::as_slice).collect::<Vec<_>>(), dim, &device);
    let fid_floor = fid(&train_codes, &real_codes)?;
    let mut real_rows = Vec::new();
    for rep in 0..a.repeats {
        let mut r = row(
            &e,
            &split.real,
            &real_joints,
            &text_codes(&captions(rep)),
            &split,
            &real_codes,
            rep as u64,
            dim,
            &device,
        )?;
        r.fid = fid_floor; // real test against real train: the floor the data sets
        real_rows.push(r);
    }
    // The foot lock on real motion: what it changes where nothing slides.
    let real_features: Vec<Features> = split.clips.iter().map(|c| c.features.clone()).collect();
    let (rf, rj) = views(&set.normalizer, &real_features, true);
    let real_locked = row(&e, &rf, &rj, &text_codes(&captions(0)), &split, &train_codes, 0, dim, &device)?;
    let frames = |c: &Clip| (c.features.frames().clamp(s.limits.min_frames, s.limits.max_frames) / 4) * 4;
    let requests = |rep: usize, w: f64, caps: &[&str]| -> Vec<GenerateRequest> {
        split
            .clips
            .iter()
            .zip(caps)
            .enumerate()
            .map(|(i, (c, cap))| GenerateRequest {
                prompt: cap.to_string(),
                frames: frames(c),
                steps: a.steps,
                guidance: w,
                seed: (rep * 100_000 + i) as u64,
            })
            .collect()
    };
    let weights: Vec<f64> = a
        .ablation
        .split(',')
        .filter(|t| !t.trim().is_empty())
        .map(|t| t.trim().parse::<f64>().map_err(|_| format!("--ablation: {t:?} is not a number")))
        .collect::<Result<_, _>>()?;
    let total = keep * (a.repeats + weights.iter().filter(|&&w| w != a.guidance).count())
        + a.mm_prompts.min(keep) * a.mm_repeats;
    let bar = indicatif::ProgressBar::new(total as u64);
    bar.set_style(indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} motions [{elapsed}<{eta}]").unwrap());
    let (mut gen_rows, mut raw_rows) = (Vec::new(), Vec::new());
    let mut by_weight: BTreeMap<String, Row> = BTreeMap::new();
    for rep in 0..a.repeats {
        let caps = captions(rep);
        let g = generate(&s, &requests(rep, a.guidance, &caps), a.batch, &bar)?;
        let score = |(f, j): Views| row(&e, &f, &j, &text_codes(&caps), &split, &real_codes, rep as u64, dim, &device);
        let r = score(views(&set.normalizer, &g, lock))?;
        if lock {
            raw_rows.push(score(views(&set.normalizer, &g, false))?);
        }
        if rep == 0 {
            by_weight.insert(format!("{}", a.guidance), r.clone());
        }
        gen_rows.push(r);
    }
    for &w in weights.iter().filter(|&&w| w != a.guidance) {
        let caps = captions(0);
        let (f, j) = views(&set.normalizer, &generate(&s, &requests(0, w, &caps), a.batch, &bar)?, lock);
        by_weight.insert(format!("{w}"), row(&e, &f, &j, &text_codes(&caps), &split, &real_codes, 0, dim, &device)?);
    }
    // MultiModality: one prompt, several seeds.
    let mut groups = Vec::new();
    for (i, c) in split.clips.iter().take(a.mm_prompts).enumerate() {
        let rs: Vec<GenerateRequest> = (0..a.mm_repeats)
            .map(|k| GenerateRequest {
                prompt: c.captions[0].caption.clone(),
                frames: frames(c),
                steps: a.steps,
                guidance: a.guidance,
                seed: (7_000_000 + i * 1000 + k) as u64,
            })
            .collect();
        let (f, _) = views(&set.normalizer, &generate(&s, &rs, a.batch, &bar)?, lock);
        groups.push(embed_motions(&e, &f.iter().map(Vec::as_slice).collect::<Vec<_>>(), dim, &device));
    }
    bar.finish_and_clear();
    let mm = multimodality(&groups, 10, 0);
    let head = "| motions | R-precision top-1 | top-2 | top-3 | FID | MM-Dist | Diversity | label accuracy | foot skating (m/s) | skating, 10 cm band |\n|---|---|---|---|---|---|---|---|---|---|";
    let mut table = vec![
        head.to_string(),
        fmt(&format!("real {} (FID: real train vs real {})", a.split, a.split), &real_rows.iter().collect::<Vec<_>>()),
    ];
    table.push(fmt(&format!("real {}, foot lock (FID against real train)", a.split), &[&real_locked]));
    let reps = if gen_rows.len() == 1 { "1 repeat".to_string() } else { format!("{} repeats", gen_rows.len()) };
    let how = if lock { "foot lock" } else { "no foot lock" };
    table.push(fmt(&format!("generated, w = {}, {how} ({reps})", a.guidance), &gen_rows.iter().collect::<Vec<_>>()));
    if !raw_rows.is_empty() {
        table.push(fmt(
            &format!("generated, w = {}, no foot lock (the same motions)", a.guidance),
            &raw_rows.iter().collect::<Vec<_>>(),
        ));
    }
    let mut ws: Vec<(&String, &Row)> = by_weight.iter().collect();
    ws.sort_by(|x, y| x.0.parse::<f64>().unwrap().total_cmp(&y.0.parse::<f64>().unwrap()));
    if weights.len() > 1 {
        for (w, r) in &ws {
            table.push(fmt(&format!("ablation: w = {w}, {how} (1 repeat)"), &[r]));
        }
    }
    let mm_line = if groups.is_empty() {
        "MultiModality: not measured (--mm-prompts 0).".to_string()
    } else {
        format!("MultiModality (w = {}): {mm:.3} over {} prompts × {} motions.", a.guidance, groups.len(), a.mm_repeats)
    };
    let text = format!(
        "{}\n\n{mm_line} {} clips of the {} split, {} DDIM steps, model {}, evaluator {}.\n\n{}",
        table.join("\n"),
        keep,
        a.split,
        a.steps,
        a.model.display(),
        a.evaluator.display(),
        by_label(&split.names, &real_rows[0], &gen_rows, how)
    );
    println!("{text}");
    write_outputs(
        &a.out,
        &text,
        &serde_json::json!({
            "split": a.split.as_str(), "clips": keep, "steps": a.steps, "guidance": a.guidance, "model": a.model.display().to_string(),
            "real": real_rows, "real_foot_lock": real_locked, "generated": gen_rows, "generated_no_foot_lock": raw_rows, "foot_lock": lock, "ablation": by_weight, "multimodality": mm, "fid_floor": fid_floor,
        }),
    )
}

/// Label accuracy per content label, real motions and generated ones over
/// every repeat, with the label each is most often mistaken for.
fn by_label(names: &[String], real: &Row, generated: &[Row], how: &str) -> String {
    let cell = |row: &[usize], k: usize| {
        let of: usize = row.iter().sum();
        let (worst, n) =
            row.iter().enumerate().filter(|&(j, _)| j != k).max_by_key(|&(_, &n)| n).map_or((k, 0), |(j, &n)| (j, n));
        let mistaken = if n == 0 { String::new() } else { format!(" (else {}: {n})", names[worst]) };
        if of == 0 {
            "-".to_string()
        } else {
            format!("{:.0} %{mistaken}", 100.0 * row[k] as f64 / of as f64)
        }
    };
    let mut lines =
        vec![format!("| content label | clips | real | generated, {how} (all repeats) |\n|---|---|---|---|")];
    for (k, name) in names.iter().enumerate() {
        let g: Vec<usize> = (0..names.len()).map(|j| generated.iter().map(|r| r.confusion[k][j]).sum()).collect();
        let of: usize = real.confusion[k].iter().sum();
        if of > 0 {
            lines.push(format!("| {name} | {of} | {} | {} |", cell(&real.confusion[k], k), cell(&g, k)));
        }
    }
    lines.join("\n") + "\n"
}

fn write_outputs(dir: &Path, table: &str, json: &serde_json::Value) -> Result<(), CliError> {
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    std::fs::write(dir.join("metrics.md"), table).map_err(io(&dir.join("metrics.md")))?;
    let json_path = dir.join("metrics.json");
    std::fs::write(&json_path, serde_json::to_vec_pretty(json).unwrap()).map_err(io(&json_path))?;
    println!("wrote {} and metrics.json", dir.join("metrics.md").display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(confusion: Vec<Vec<usize>>) -> Row {
        Row {
            r_precision: vec![],
            fid: 0.0,
            mm_dist: 0.0,
            diversity: 0.0,
            label_accuracy: 0.0,
            confusion,
            skating_m_s: 0.0,
            skating_wide_m_s: 0.0,
        }
    }

    #[test]
    fn by_label_names_the_label_each_is_mistaken_for() {
        let names: Vec<String> = ["raise", "wave", "unseen"].map(String::from).to_vec();
        let real = row(vec![vec![4, 0, 0], vec![3, 1, 0], vec![0, 0, 0]]);
        let generated =
            [row(vec![vec![2, 2, 0], vec![1, 3, 0], vec![0; 3]]), row(vec![vec![4, 0, 0], vec![4, 0, 0], vec![0; 3]])];
        let t = by_label(&names, &real, &generated, "lock");
        assert!(t.contains("| raise | 4 | 100 % | 75 % (else wave: 2) |"), "{t}");
        assert!(t.contains("| wave | 4 | 25 % (else raise: 3) | 38 % (else raise: 5) |"), "{t}");
        assert!(!t.contains("unseen"), "a label without test clips has no row: {t}");
    }
}
