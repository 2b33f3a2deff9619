//! Training the evaluator on the training split: a symmetric InfoNCE loss
//! between motion and text codes (TMR's, temperature 0.1, other captions of
//! nearly the same meaning removed from the negatives) plus cross-entropy of
//! the content-label classifier, on random crops of the clips.

use super::encoders::{motion_batch, Evaluator, EvaluatorConfig};
use super::metrics::r_precision;
use super::EvalError;
use crate::text::TextEncoder;
use crate::training::{io, RunLog};
use burn::module::Module;
use burn::optim::{AdamWConfig, GradientsParams};
use burn::tensor::activation::log_softmax;
use burn::tensor::{Device, Tensor, TensorData};
use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};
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

/// The symmetric InfoNCE loss of a batch of (motion, caption) pairs.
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

/// Train on `train` (validating on `val`), writing `out/evaluator.bin` (the
/// weights of the best validation top-3) and `out/log.jsonl`. `device` must
/// have autodiff. Returns the best validation numbers.
pub fn train(
    device: &Device,
    cfg: &EvaluatorTrainConfig,
    train: &[EvalClip],
    val: &[EvalClip],
    table: &[Vec<f32>],
    out: &Path,
    mut progress: impl FnMut(usize, f64),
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
    std::fs::create_dir_all(out).map_err(io(out))?;
    let mut log = RunLog::open(out, false)?;
    device.seed(cfg.seed);
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut model = cfg.evaluator.init(device)?;
    let mut optim = AdamWConfig::new().with_weight_decay(cfg.weight_decay).init();
    let dim = cfg.evaluator.feature_dim;
    let mut best: Option<EvalValidation> = None;
    let (mut sum, mut n) = (0.0, 0usize);
    for step in 1..=cfg.steps {
        let lr = cfg.lr * (step as f64 / cfg.warmup_steps.max(1) as f64).min(1.0);
        let loss = step_loss(&model, train, &labelled, table, cfg, &mut rng, device);
        let v = loss.clone().into_scalar::<f32>() as f64;
        if !v.is_finite() {
            return Err(EvalError::Diverged { step, loss: v });
        }
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        model = optim.step(lr, model, grads);
        (sum, n) = (sum + v, n + 1);
        log.step();
        progress(step, v);
        if step % 50 == 0 {
            log.train(serde_json::json!({"step": step, "loss": sum / n as f64}))?;
            (sum, n) = (0.0, 0);
        }
        if step % cfg.val_every.max(1) == 0 || step == cfg.steps {
            let valid = model.valid();
            let r = validate(&valid, val, table, dim, &valid.motion.devices()[0]);
            log.val(serde_json::json!({"step": step, "val": r}))?;
            if best.is_none_or(|b| r.r_precision_top3 + r.label_accuracy > b.r_precision_top3 + b.label_accuracy) {
                best = Some(r);
                let path = out.join("evaluator.bin");
                std::fs::write(&path, valid.to_bytes(&cfg.evaluator)?).map_err(io(&path))?;
            }
        }
    }
    best.ok_or_else(|| EvalError::TooFew("no validation ran".into()))
}

#[cfg(test)]
mod tests {
    use super::*;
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
            train(&device.clone().autodiff(), &cfg, &clips(48, 1), &clips(64, 2), &table, &dir, |_, _| {}).unwrap();
        assert_eq!(best.label_accuracy, 1.0, "{best:?}");
        let (e, _) = Evaluator::load_bytes(&std::fs::read(dir.join("evaluator.bin")).unwrap(), &device).unwrap();
        assert_eq!(validate(&e, &clips(64, 2), &table, 6, &device).label_accuracy, 1.0);
        let log = std::fs::read_to_string(dir.join("log.jsonl")).unwrap();
        assert!(log.contains("\"val\""));
        assert!(train(&device.clone().autodiff(), &cfg, &clips(4, 1), &clips(4, 2), &table, &dir, |_, _| {})
            .unwrap_err()
            .to_string()
            .contains("too few"));
        let _ = std::fs::remove_dir_all(dir);
    }
}
