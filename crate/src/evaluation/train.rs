//! Training the evaluator on the training split: a symmetric InfoNCE loss
//! between motion and text codes (TMR's, temperature 0.1, other captions of
//! nearly the same meaning removed from the negatives) plus cross-entropy of
//! the content-label classifier, on random crops of the clips.

use super::encoders::{motion_batch, Evaluator, EvaluatorConfig};
use super::metrics::r_precision;
use super::EvalError;
use crate::text::TextEncoder;
use crate::training::{io, LoopConfig, LrSchedule, Run, Task, TrainError, Validation};
use burn::module::Module;
use burn::optim::{AdamWConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::activation::log_softmax;
use burn::tensor::{Device, Tensor, TensorData};
use rand::rngs::ChaCha8Rng;
use rand::RngExt;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// One motion for the evaluator: z-normalised features, the rows of its
/// captions in the sentence table, and its content label if it has one.
#[derive(Debug, Clone)]
pub struct EvalClip {
    pub name: String,
    pub features: Vec<f32>,
    pub frames: usize,
    pub sentences: Vec<usize>,
    pub label: Option<usize>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EvaluatorTrainConfig {
    pub evaluator: EvaluatorConfig,
    pub seed: u64,
    pub batch_size: usize,
    pub steps: usize,
    pub lr: f64,
    pub weight_decay: f32,
    pub warmup_steps: usize,
    pub temperature: f64,
    /// Another caption whose sentence embedding is at least this close
    /// (cosine) to the positive is not used as a negative.
    pub same_text: f32,
    /// Training crops are this many frames at least and at most.
    pub min_crop: usize,
    pub max_crop: usize,
    pub val_every: usize,
    #[serde(default = "fifty")]
    pub log_every: usize,
    #[serde(default = "five")]
    pub checkpoint_minutes: f64,
}

fn fifty() -> usize {
    50
}

fn five() -> f64 {
    5.0
}

impl EvaluatorTrainConfig {
    pub fn new(evaluator: EvaluatorConfig) -> Self {
        EvaluatorTrainConfig {
            evaluator,
            seed: 7,
            batch_size: 64,
            steps: 2000,
            lr: 1e-3,
            weight_decay: 1e-4,
            warmup_steps: 100,
            temperature: 0.1,
            same_text: 0.95,
            min_crop: 40,
            max_crop: 160,
            val_every: 250,
            log_every: fifty(),
            checkpoint_minutes: five(),
        }
    }
}

/// Unit-norm sentence embeddings (MiniLM mean pooling) of `captions`, in batches.
pub fn sentence_table(
    encoder: &TextEncoder,
    captions: &[String],
    batch: usize,
    mut progress: impl FnMut(usize),
) -> Result<Vec<Vec<f32>>, EvalError> {
    let mut out = Vec::with_capacity(captions.len());
    for chunk in captions.chunks(batch.max(1)) {
        let tokens = chunk.iter().map(|c| encoder.tokenizer().encode(c)).collect::<Result<Vec<_>, _>>()?;
        let e = encoder.forward(tokens)?.sentence_embeddings();
        let h = e.dims()[1];
        let v: Vec<f32> = e.into_data().try_into_vec_as().map_err(|e| EvalError::Tensor(format!("{e:?}")))?;
        out.extend(v.chunks(h).map(<[f32]>::to_vec));
        progress(out.len());
    }
    Ok(out)
}

/// Codes of many motions, batched by similar length (order kept).
pub fn embed_motions(e: &Evaluator, motions: &[&[f32]], dim: usize, device: &Device) -> Vec<Vec<f32>> {
    run_batched(motions, dim, |x, l| e.embed_motion(x, l), device)
}

/// Classifier logits of many motions (order kept).
pub fn classify_motions(e: &Evaluator, motions: &[&[f32]], dim: usize, device: &Device) -> Vec<Vec<f32>> {
    run_batched(motions, dim, |x, l| e.classify(x, l), device)
}

fn run_batched(
    motions: &[&[f32]],
    dim: usize,
    f: impl Fn(Tensor<3>, &[usize]) -> Tensor<2>,
    device: &Device,
) -> Vec<Vec<f32>> {
    let mut order: Vec<usize> = (0..motions.len()).collect();
    order.sort_by_key(|&i| motions[i].len());
    let mut out = vec![Vec::new(); motions.len()];
    for chunk in order.chunks(64) {
        let rows: Vec<&[f32]> = chunk.iter().map(|&i| motions[i]).collect();
        let (x, l) = motion_batch(&rows, dim, device);
        let y = f(x, &l);
        let k = y.dims()[1];
        let v: Vec<f32> = y.into_data().try_into_vec_as().expect("f32 codes");
        for (&i, c) in chunk.iter().zip(v.chunks(k)) {
            out[i] = c.to_vec();
        }
    }
    out
}

/// Text codes of sentence-table rows.
pub fn embed_sentences(e: &Evaluator, table: &[Vec<f32>], rows: &[usize], device: &Device) -> Vec<Vec<f32>> {
    let mut out = Vec::with_capacity(rows.len());
    for chunk in rows.chunks(256) {
        let y = e.text_codes(table, chunk, device);
        let k = y.dims()[1];
        out.extend(y.into_data().try_into_vec_as::<f32>().expect("f32 codes").chunks(k).map(<[f32]>::to_vec));
    }
    out
}

fn crop<'a>(c: &'a EvalClip, len: usize, dim: usize, rng: &mut ChaCha8Rng) -> &'a [f32] {
    let n = c.frames.min(len);
    let start = rng.random_range(0..=c.frames - n);
    &c.features[start * dim..(start + n) * dim]
}

fn cosine(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// The loss of one training step: a batch of caption pairs for the contrastive
/// term and a batch of labelled clips for the classifier, drawn from `rng`.
pub fn step_loss(
    model: &Evaluator,
    train: &[EvalClip],
    labelled: &[&EvalClip],
    table: &[Vec<f32>],
    cfg: &EvaluatorTrainConfig,
    rng: &mut ChaCha8Rng,
    device: &Device,
) -> Tensor<1> {
    let pairs: Vec<&EvalClip> = (0..cfg.batch_size).map(|_| &train[rng.random_range(0..train.len())]).collect();
    let labels: Vec<&EvalClip> = (0..cfg.batch_size).map(|_| labelled[rng.random_range(0..labelled.len())]).collect();
    contrastive(model, &pairs, table, cfg, rng, device) + classification(model, &labels, cfg, rng, device)
}

fn contrastive(
    e: &Evaluator,
    clips: &[&EvalClip],
    table: &[Vec<f32>],
    cfg: &EvaluatorTrainConfig,
    rng: &mut ChaCha8Rng,
    device: &Device,
) -> Tensor<1> {
    let dim = cfg.evaluator.feature_dim;
    let len = rng.random_range(cfg.min_crop..=cfg.max_crop);
    let rows: Vec<&[f32]> = clips.iter().map(|c| crop(c, len, dim, rng)).collect();
    let sent: Vec<usize> = clips.iter().map(|c| c.sentences[rng.random_range(0..c.sentences.len())]).collect();
    let (x, l) = motion_batch(&rows, dim, device);
    let m = e.embed_motion(x, &l);
    let t = e.text_codes(table, &sent, device);
    let b = clips.len();
    // Near-duplicate captions are not negatives: their logits are pushed to -inf.
    let mask: Vec<f32> = (0..b * b)
        .map(|k| {
            let (i, j) = (k / b, k % b);
            if i != j && cosine(&table[sent[i]], &table[sent[j]]) >= cfg.same_text {
                -1e4
            } else {
                0.0
            }
        })
        .collect();
    let mask = Tensor::<2>::from_data(TensorData::new(mask, [b, b]), device);
    let logits = m.matmul(t.transpose()) / cfg.temperature + mask;
    let eye = Tensor::<2>::eye(b, device);
    let rows = (log_softmax(logits.clone(), 1) * eye.clone()).sum();
    let cols = (log_softmax(logits, 0) * eye).sum();
    (rows + cols).reshape([1]) / (-2.0 * b as f64)
}

/// Cross-entropy of the label classifier on a batch of labelled clips.
fn classification(
    e: &Evaluator,
    clips: &[&EvalClip],
    cfg: &EvaluatorTrainConfig,
    rng: &mut ChaCha8Rng,
    device: &Device,
) -> Tensor<1> {
    let dim = cfg.evaluator.feature_dim;
    let len = rng.random_range(cfg.min_crop..=cfg.max_crop);
    let rows: Vec<&[f32]> = clips.iter().map(|c| crop(c, len, dim, rng)).collect();
    let (x, l) = motion_batch(&rows, dim, device);
    let logits = e.classify(x, &l);
    let k = logits.dims()[1];
    let target: Vec<f32> =
        clips.iter().flat_map(|c| (0..k).map(move |j| if Some(j) == c.label { 1.0 } else { 0.0 })).collect();
    let target = Tensor::<2>::from_data(TensorData::new(target, [clips.len(), k]), device);
    (log_softmax(logits, 1) * target).sum().reshape([1]) / -(clips.len() as f64)
}

impl Evaluator {
    /// Text codes [rows, E] of sentence-table rows.
    fn text_codes(&self, table: &[Vec<f32>], rows: &[usize], device: &Device) -> Tensor<2> {
        let h = table[rows[0]].len();
        let v: Vec<f32> = rows.iter().flat_map(|&r| table[r].iter().copied()).collect();
        self.embed_text(Tensor::from_data(TensorData::new(v, [rows.len(), h]), device))
    }
}

/// Validation numbers: retrieval of the first caption among 32, and label accuracy.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct EvalValidation {
    pub r_precision_top1: f64,
    pub r_precision_top3: f64,
    pub label_accuracy: f64,
}

pub fn validate(e: &Evaluator, clips: &[EvalClip], table: &[Vec<f32>], dim: usize, device: &Device) -> EvalValidation {
    let motions: Vec<&[f32]> = clips.iter().map(|c| c.features.as_slice()).collect();
    let m = embed_motions(e, &motions, dim, device);
    let t = embed_sentences(e, table, &clips.iter().map(|c| c.sentences[0]).collect::<Vec<_>>(), device);
    let r = r_precision(&m, &t, 32, 3, 0);
    let labelled: Vec<&EvalClip> = clips.iter().filter(|c| c.label.is_some()).collect();
    let logits = classify_motions(e, &labelled.iter().map(|c| c.features.as_slice()).collect::<Vec<_>>(), dim, device);
    let right = labelled.iter().zip(&logits).filter(|(c, l)| c.label == Some(argmax(l))).count();
    EvalValidation {
        r_precision_top1: r[0],
        r_precision_top3: r[2],
        label_accuracy: right as f64 / labelled.len().max(1) as f64,
    }
}

pub fn argmax(v: &[f32]) -> usize {
    v.iter().enumerate().fold((0, f32::NEG_INFINITY), |(bi, bv), (i, &x)| if x > bv { (i, x) } else { (bi, bv) }).0
}

/// The evaluator's part of a run.
struct EvaluatorTask<'a> {
    cfg: &'a EvaluatorTrainConfig,
    train: &'a [EvalClip],
    labelled: Vec<&'a EvalClip>,
    val: &'a [EvalClip],
    table: &'a [Vec<f32>],
    last: Option<EvalValidation>,
    best: Option<EvalValidation>,
}

impl Task for EvaluatorTask<'_> {
    type Model = Evaluator;
    type Loss = f64;

    fn name(&self) -> &'static str {
        "evaluator"
    }

    fn loop_config(&self) -> LoopConfig {
        let c = self.cfg;
        LoopConfig {
            seed: c.seed,
            max_steps: c.steps,
            log_every: c.log_every,
            val_every: c.val_every,
            checkpoint_minutes: c.checkpoint_minutes,
        }
    }

    fn schedule(&self) -> LrSchedule {
        let c = self.cfg;
        LrSchedule { lr: c.lr, warmup_steps: c.warmup_steps, milestones: vec![], gamma: 1.0, max_steps: c.steps }
    }

    fn optimizer(&self) -> ModuleOptimizer {
        AdamWConfig::new().with_weight_decay(self.cfg.weight_decay).init()
    }

    fn model_config(&self) -> serde_json::Value {
        serde_json::to_value(&self.cfg.evaluator).expect("an evaluator config serialises")
    }

    fn train_config(&self) -> serde_json::Value {
        serde_json::to_value(self.cfg).expect("a train config serialises")
    }

    fn new_model(&self, device: &Device) -> Result<Evaluator, TrainError> {
        Ok(self.cfg.evaluator.init(device)?)
    }

    fn step(
        &mut self,
        model: &Evaluator,
        _step: usize,
        rng: &mut ChaCha8Rng,
        device: &Device,
    ) -> Result<(f64, GradientsParams), TrainError> {
        let loss = step_loss(model, self.train, &self.labelled, self.table, self.cfg, rng, device);
        let v = loss.clone().into_scalar::<f32>() as f64;
        Ok((v, GradientsParams::from_grads(loss.backward(), model)))
    }

    /// Retrieval and label accuracy; the score ranks their sum.
    fn validate(&mut self, model: &Evaluator) -> Result<Option<Validation>, TrainError> {
        let r = validate(model, self.val, self.table, self.cfg.evaluator.feature_dim, &model.motion.devices()[0]);
        self.last = Some(r);
        Ok(Some(Validation {
            fields: serde_json::json!({ "val": r }),
            score: -(r.r_precision_top3 + r.label_accuracy),
            summary: format!(
                "R-precision top-1 {:.3}, top-3 {:.3}, label accuracy {:.3}",
                r.r_precision_top1, r.r_precision_top3, r.label_accuracy
            ),
        }))
    }

    fn best(&mut self, model: &Evaluator, dir: &Path) -> Result<(), TrainError> {
        self.best = self.last;
        let path = dir.join("evaluator.safetensors");
        std::fs::write(&path, model.to_bytes(&self.cfg.evaluator)?).map_err(io(&path))
    }
}

/// Train on `train` (validating on `val`) in the shared loop
/// ([`crate::training::run`]), writing into `run.dir` the checkpoint,
/// `evaluator.safetensors` (the weights of the best validation top-3 plus label
/// accuracy) and `log.jsonl`. `device` must have autodiff. Returns this
/// run's best validation numbers (the last ones when a resumed run found
/// none better than before).
pub fn train(
    device: &Device,
    cfg: &EvaluatorTrainConfig,
    train: &[EvalClip],
    val: &[EvalClip],
    table: &[Vec<f32>],
    run: Run<'_, Evaluator>,
) -> Result<EvalValidation, EvalError> {
    let labelled: Vec<&EvalClip> = train.iter().filter(|c| c.label.is_some()).collect();
    if train.len() < cfg.batch_size || labelled.len() < cfg.batch_size || val.is_empty() {
        return Err(EvalError::TooFew(format!(
            "too few clips for batches of {}: {} train ({} labelled), {} val",
            cfg.batch_size,
            train.len(),
            labelled.len(),
            val.len()
        )));
    }
    let mut task = EvaluatorTask { cfg, train, labelled, val, table, last: None, best: None };
    crate::training::run(&mut task, device, run)?;
    task.best.or(task.last).ok_or_else(|| EvalError::TooFew("no validation ran".into()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    /// Two kinds of motion (features around +1 or −1), each with its own caption.
    fn clips(n: usize, seed: u64) -> Vec<EvalClip> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|i| {
                let (k, frames) = (i % 2, rng.random_range(40..70));
                let centre = if k == 0 { 1.0 } else { -1.0 };
                let noise = Normal::new(centre, 0.5).unwrap();
                EvalClip {
                    name: format!("c{i}"),
                    features: (0..frames * 6).map(|_| noise.sample(&mut rng)).collect(),
                    frames,
                    sentences: vec![k],
                    label: Some(k),
                }
            })
            .collect()
    }

    #[test]
    fn learns_two_separable_kinds_and_saves_the_best() {
        let dir = std::env::temp_dir().join(format!("salad-evaluator-test-{}", std::process::id()));
        let ecfg =
            EvaluatorConfig { feature_dim: 6, hidden: 16, embed: 8, text_dim: 4, labels: vec!["a".into(), "b".into()] };
        let cfg = EvaluatorTrainConfig {
            batch_size: 16,
            steps: 60,
            lr: 3e-3,
            warmup_steps: 5,
            val_every: 30,
            min_crop: 30,
            max_crop: 50,
            ..EvaluatorTrainConfig::new(ecfg)
        };
        let table = vec![vec![1.0, 0.0, 0.0, 0.0], vec![0.0, 1.0, 0.0, 0.0]];
        let device = Device::flex();
        let best =
            train(&device.clone().autodiff(), &cfg, &clips(48, 1), &clips(64, 2), &table, Run::new(&dir)).unwrap();
        assert_eq!(best.label_accuracy, 1.0, "{best:?}");
        let (e, _) =
            Evaluator::load_bytes(&std::fs::read(dir.join("evaluator.safetensors")).unwrap(), &device).unwrap();
        assert_eq!(validate(&e, &clips(64, 2), &table, 6, &device).label_accuracy, 1.0);
        let log = std::fs::read_to_string(dir.join("log.jsonl")).unwrap();
        assert!(log.contains("\"val\""));
        assert!(train(&device.clone().autodiff(), &cfg, &clips(4, 1), &clips(4, 2), &table, Run::new(&dir))
            .unwrap_err()
            .to_string()
            .contains("too few"));
        let _ = std::fs::remove_dir_all(dir);
    }
}
