//! The loop every model trains in. A model is a [`Task`]: it draws a batch
//! and returns the loss and gradients of a step, validates, and writes its
//! weights; the loop owns the rest (schedule, optimiser step, the log,
//! the best score, checkpoints, resume, progress).

use super::checkpoint::{self, RngState, RunState};
use super::{io, CheckpointClock, LrSchedule, RunLog, TrainError};
use burn::module::Module;
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::tensor::Device;
use rand::rngs::ChaCha8Rng;
use rand::SeedableRng;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The loop's own settings, the same for every model.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopConfig {
    /// Seeds the data stream and the backend's generator (dropout, initial weights).
    pub seed: u64,
    pub max_steps: usize,
    /// The log's train rows average this many steps.
    pub log_every: usize,
    /// Validation every this many steps, and at the end (0: only at the end).
    pub val_every: usize,
    /// A checkpoint at most this many minutes apart, and at the end.
    pub checkpoint_minutes: f64,
}

/// The loss terms of one step: what the log averages and prints.
pub trait Terms: Clone + Default + Serialize {
    /// The optimised total (a non-finite one stops the run).
    fn total(&self) -> f64;
    fn add(&mut self, other: &Self);
    fn scaled(&self, s: f64) -> Self;
    /// The progress bar's message.
    fn describe(&self) -> String {
        format!("loss {:.4}", self.total())
    }
}

impl Terms for f64 {
    fn total(&self) -> f64 {
        *self
    }
    fn add(&mut self, other: &Self) {
        *self += other;
    }
    fn scaled(&self, s: f64) -> Self {
        self * s
    }
}

/// What a validation found.
#[derive(Debug, Clone)]
pub struct Validation {
    /// The log's `val` row (the loop adds `step` and `kind`).
    pub fields: serde_json::Value,
    /// Lower is better; the run keeps the best and calls [`Task::best`].
    pub score: f64,
    /// One line for the terminal.
    pub summary: String,
}

/// One model's part of a run.
pub trait Task {
    type Model: Module;
    type Loss: Terms;

    /// The model's name in messages ("VAE", "denoiser", ...).
    fn name(&self) -> &'static str;
    fn loop_config(&self) -> LoopConfig;
    fn schedule(&self) -> LrSchedule;
    /// A fresh optimiser (also the kind a checkpoint's moments load into).
    fn optimizer(&self) -> ModuleOptimizer;
    /// The architecture as JSON: a checkpoint of another one does not resume.
    fn model_config(&self) -> serde_json::Value;
    /// The whole run configuration, kept in the checkpoint for the record.
    fn train_config(&self) -> serde_json::Value;
    /// An untrained model of the architecture.
    fn new_model(&self, device: &Device) -> Result<Self::Model, TrainError>;
    /// Where a fresh run starts (fine-tuning starts from given weights).
    fn initial_model(&self, device: &Device) -> Result<Self::Model, TrainError> {
        self.new_model(device)
    }
    /// Step `step` (0-based): a batch drawn from `rng`, its loss and gradients.
    fn step(
        &mut self,
        model: &Self::Model,
        step: usize,
        rng: &mut ChaCha8Rng,
        device: &Device,
    ) -> Result<(Self::Loss, GradientsParams), TrainError>;
    /// Validates the inference copy of the model (None: nothing to validate on).
    fn validate(&mut self, _model: &Self::Model) -> Result<Option<Validation>, TrainError> {
        Ok(None)
    }
    /// A new best validation score: e.g. keep these weights.
    fn best(&mut self, _model: &Self::Model, _dir: &Path) -> Result<(), TrainError> {
        Ok(())
    }
    /// A checkpoint was written: e.g. the weights for shipping beside it.
    fn checkpointed(&mut self, _model: &Self::Model, _dir: &Path) -> Result<(), TrainError> {
        Ok(())
    }
}

/// What a caller sees of a run as it goes.
pub trait Observer<M> {
    fn step(&mut self, _step: usize, _loss: f64, _detail: &str) {}
    fn validated(&mut self, _step: usize, _summary: &str) {}
    /// After each checkpoint, with the inference copy of the model (e.g. to render samples).
    fn checkpoint(&mut self, _step: usize, _model: &M) -> Result<(), TrainError> {
        Ok(())
    }
    fn finished(&mut self) {}
}

/// An observer that watches nothing.
pub struct Quiet;

impl<M> Observer<M> for Quiet {}

/// Where a run writes, whether it goes on from a checkpoint there, and who watches.
pub struct Run<'a, M> {
    pub dir: PathBuf,
    pub resume: bool,
    pub observer: Box<dyn Observer<M> + 'a>,
}

impl<'a, M> Run<'a, M> {
    /// A fresh, unobserved run writing into `dir`.
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        Run { dir: dir.into(), resume: false, observer: Box::new(Quiet) }
    }

    /// Go on from `dir/checkpoint` when there is one (else start afresh).
    pub fn resume(self, resume: bool) -> Self {
        Run { resume, ..self }
    }

    pub fn observer(self, observer: impl Observer<M> + 'a) -> Self {
        Run { observer: Box::new(observer), ..self }
    }
}

/// How a run ended.
#[derive(Debug, Clone)]
pub struct Summary<L> {
    pub steps: usize,
    /// The step the run went on from, if it resumed.
    pub resumed_from: Option<usize>,
    /// Mean loss terms over the last logging interval.
    pub last_train: L,
    pub best_val: Option<f64>,
    /// Training time over the first run and every resume.
    pub elapsed_s: f64,
}

/// Trains `task`'s model on `device` (which must have autodiff) up to its
/// `max_steps`. Writes into `run.dir`: `checkpoint/` ([`checkpoint`]),
/// `log.jsonl` (`{"kind":"train","step","lr","loss","steps_per_s"}` every
/// `log_every` steps, `{"kind":"val","step",...}` at each validation),
/// and whatever the task writes at checkpoints and new bests.
pub fn run<T: Task>(
    task: &mut T,
    device: &Device,
    mut run: Run<'_, T::Model>,
) -> Result<(T::Model, Summary<T::Loss>), TrainError> {
    let cfg = task.loop_config();
    let schedule = task.schedule();
    let dir = run.dir.clone();
    std::fs::create_dir_all(&dir).map_err(io(&dir))?;
    let wanted = task.model_config();
    let loaded = if run.resume {
        checkpoint::load(&dir, task.optimizer(), |state| {
            if state.model != wanted {
                return Err(TrainError::Config(format!(
                    "the checkpoint's {} config {} differs from the requested {wanted}",
                    task.name(),
                    state.model
                )));
            }
            task.new_model(device)
        })?
    } else {
        None
    };
    let resumed = loaded.is_some();
    let (mut model, mut optim, mut state) = match loaded {
        Some(l) => (l.model, l.optim, l.state),
        None => {
            device.seed(cfg.seed);
            let state = RunState {
                step: 0,
                rng: RngState::of(&ChaCha8Rng::seed_from_u64(cfg.seed)),
                model: wanted,
                train_config: serde_json::Value::Null,
                best_val: None,
                elapsed_s: 0.0,
            };
            (task.initial_model(device)?, task.optimizer(), state)
        }
    };
    state.train_config = task.train_config();
    let resumed_from = resumed.then_some(state.step);
    let mut rng = state.rng.restore().map_err(|e| TrainError::Checkpoint {
        path: dir.join("checkpoint"),
        message: format!("bad RNG position {:?}: {e}", state.rng.word_pos),
    })?;
    // Dropout masks come from the backend's generator, which cannot be saved: reseeded per run.
    device.seed(cfg.seed ^ (state.step as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));

    let mut log = RunLog::open(&dir, resumed)?;
    let (started, before) = (Instant::now(), state.elapsed_s);
    let mut clock = CheckpointClock::new(cfg.checkpoint_minutes);
    let (mut sum, mut n) = (T::Loss::default(), 0usize);
    let mut last_train = T::Loss::default();
    while state.step < cfg.max_steps {
        let lr = schedule.at(state.step);
        let (loss, grads) = task.step(&model, state.step, &mut rng, device)?;
        let total = loss.total();
        if !total.is_finite() {
            return Err(TrainError::Diverged { step: state.step, loss: total });
        }
        model = optim.step(lr, model, grads);
        state.step += 1;
        sum.add(&loss);
        n += 1;
        log.step();
        run.observer.step(state.step, total, &loss.describe());
        let done = state.step == cfg.max_steps;
        if state.step.is_multiple_of(cfg.log_every.max(1)) || done {
            last_train = sum.scaled(1.0 / n as f64);
            log.train(serde_json::json!({"step": state.step, "lr": lr, "loss": last_train}))?;
            (sum, n) = (T::Loss::default(), 0);
        }
        if cfg.val_every > 0 && state.step.is_multiple_of(cfg.val_every) || done {
            let valid = model.valid();
            if let Some(v) = task.validate(&valid)? {
                let mut row = v.fields;
                row["step"] = state.step.into();
                log.val(row)?;
                run.observer.validated(state.step, &v.summary);
                if state.best_val.is_none_or(|b| v.score < b) {
                    state.best_val = Some(v.score);
                    task.best(&valid, &dir)?;
                }
            }
        }
        if done || clock.due() {
            state.rng = RngState::of(&rng);
            state.elapsed_s = before + started.elapsed().as_secs_f64();
            checkpoint::save(&dir, &model, &optim, &state)?;
            let valid = model.valid();
            task.checkpointed(&valid, &dir)?;
            run.observer.checkpoint(state.step, &valid)?;
            clock.restart();
        }
    }
    run.observer.finished();
    let summary = Summary {
        steps: state.step,
        resumed_from,
        last_train,
        best_val: state.best_val,
        elapsed_s: before + started.elapsed().as_secs_f64(),
    };
    Ok((model, summary))
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::{Linear, LinearConfig};
    use burn::optim::SgdConfig;
    use burn::tensor::{Tensor, TensorData};
    use rand::RngExt;

    /// Fits y = 3x with one linear unit; `width` is its architecture.
    struct Line {
        max_steps: usize,
        width: usize,
        nan_at: Option<usize>,
        bests: Vec<usize>,
        checkpoints: usize,
        step: usize,
    }

    impl Line {
        fn new(max_steps: usize) -> Self {
            Line { max_steps, width: 1, nan_at: None, bests: vec![], checkpoints: 0, step: 0 }
        }
    }

    impl Task for Line {
        type Model = Linear;
        type Loss = f64;

        fn name(&self) -> &'static str {
            "line"
        }
        fn loop_config(&self) -> LoopConfig {
            LoopConfig { seed: 5, max_steps: self.max_steps, log_every: 2, val_every: 3, checkpoint_minutes: 1e9 }
        }
        fn schedule(&self) -> LrSchedule {
            LrSchedule { lr: 0.5, warmup_steps: 2, milestones: vec![], gamma: 1.0, max_steps: self.max_steps }
        }
        fn optimizer(&self) -> ModuleOptimizer {
            SgdConfig::new().init()
        }
        fn model_config(&self) -> serde_json::Value {
            serde_json::json!({ "width": self.width })
        }
        fn train_config(&self) -> serde_json::Value {
            serde_json::json!({ "max_steps": self.max_steps })
        }
        fn new_model(&self, device: &Device) -> Result<Linear, TrainError> {
            Ok(LinearConfig::new(self.width, 1).init(device))
        }
        fn step(
            &mut self,
            model: &Linear,
            step: usize,
            rng: &mut ChaCha8Rng,
            device: &Device,
        ) -> Result<(f64, GradientsParams), TrainError> {
            self.step = step;
            let x: Vec<f32> = (0..8).map(|_| rng.random_range(-1.0..1.0)).collect();
            let y: Vec<f32> = x.iter().map(|v| 3.0 * v).collect();
            let x = Tensor::<2>::from_data(TensorData::new(x, [8, 1]), device);
            let y = Tensor::<2>::from_data(TensorData::new(y, [8, 1]), device);
            let loss = (model.forward(x) - y).powi_scalar(2).mean().reshape([1]);
            let v = if self.nan_at == Some(step) { f64::NAN } else { loss.clone().into_scalar::<f32>() as f64 };
            Ok((v, GradientsParams::from_grads(loss.backward(), model)))
        }
        fn validate(&mut self, model: &Linear) -> Result<Option<Validation>, TrainError> {
            let w: f32 = model.weight.val().into_scalar();
            let err = (w as f64 - 3.0).abs();
            Ok(Some(Validation { fields: serde_json::json!({ "err": err }), score: err, summary: String::new() }))
        }
        fn best(&mut self, _model: &Linear, _dir: &Path) -> Result<(), TrainError> {
            self.bests.push(self.step + 1);
            Ok(())
        }
        fn checkpointed(&mut self, _model: &Linear, _dir: &Path) -> Result<(), TrainError> {
            self.checkpoints += 1;
            Ok(())
        }
    }

    #[derive(Default)]
    struct Seen {
        steps: Vec<usize>,
        checkpoints: Vec<usize>,
        finished: bool,
    }

    impl Observer<Linear> for &mut Seen {
        fn step(&mut self, step: usize, _loss: f64, detail: &str) {
            assert!(detail.starts_with("loss "));
            self.steps.push(step);
        }
        fn checkpoint(&mut self, step: usize, _model: &Linear) -> Result<(), TrainError> {
            self.checkpoints.push(step);
            Ok(())
        }
        fn finished(&mut self) {
            self.finished = true;
        }
    }

    fn rows(dir: &Path) -> Vec<serde_json::Value> {
        let text = std::fs::read_to_string(dir.join("log.jsonl")).unwrap();
        text.lines().map(|l| serde_json::from_str(l).unwrap()).collect()
    }

    fn weight(m: &Linear) -> Vec<f32> {
        m.weight.val().into_data().try_to_vec::<f32>().unwrap()
    }

    fn temp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("salad-loop-{name}-{}", std::process::id()));
        std::fs::remove_dir_all(&d).ok();
        d
    }

    #[test]
    fn learns_logs_validates_and_resumes_exactly() {
        let device = Device::flex().autodiff();
        let (a, b) = (temp("a"), temp("b"));
        // Uninterrupted: 12 steps.
        let mut seen = Seen::default();
        let mut task = Line::new(12);
        let (whole, s) = run(&mut task, &device, Run::new(&a).observer(&mut seen)).unwrap();
        assert_eq!((s.steps, s.resumed_from), (12, None));
        assert!((weight(&whole)[0] - 3.0).abs() < 0.5, "learns the slope: {:?}", weight(&whole));
        assert_eq!(seen.steps, (1..=12).collect::<Vec<_>>());
        assert_eq!((seen.checkpoints, task.checkpoints, seen.finished), (vec![12], 1, true));
        let log = rows(&a);
        let train: Vec<u64> =
            log.iter().filter(|r| r["kind"] == "train").map(|r| r["step"].as_u64().unwrap()).collect();
        let val: Vec<u64> = log.iter().filter(|r| r["kind"] == "val").map(|r| r["step"].as_u64().unwrap()).collect();
        assert_eq!((train, val), (vec![2, 4, 6, 8, 10, 12], vec![3, 6, 9, 12]));
        assert!((log[0]["lr"].as_f64().unwrap() - 0.5).abs() < 1e-12, "warm-up ends at step 2");
        assert!(!task.bests.is_empty() && task.bests[0] == 3, "{:?}", task.bests);
        // Interrupted after 7 steps, resumed to 12: the same weights, the log goes on.
        run(&mut Line::new(7), &device, Run::new(&b)).unwrap();
        let (resumed, s) = run(&mut Line::new(12), &device, Run::new(&b).resume(true)).unwrap();
        assert_eq!((s.steps, s.resumed_from), (12, Some(7)));
        assert_eq!(weight(&resumed), weight(&whole), "resumed training differs from uninterrupted training");
        let steps: Vec<u64> = rows(&b).iter().map(|r| r["step"].as_u64().unwrap()).collect();
        assert_eq!(steps.last(), Some(&12));
        assert!(steps.windows(2).all(|w| w[0] <= w[1]), "{steps:?}");
        // Another architecture does not resume; a fresh run starts the log over.
        let other = Line { width: 2, ..Line::new(14) };
        let err = run(&mut { other }, &device, Run::new(&b).resume(true)).unwrap_err();
        assert!(matches!(&err, TrainError::Config(m) if m.contains("line config") && m.contains("differs")), "{err}");
        run(&mut Line::new(2), &device, Run::new(&b)).unwrap();
        assert_eq!(rows(&b).len(), 2, "one train and one val row");
        for d in [a, b] {
            std::fs::remove_dir_all(d).ok();
        }
    }

    #[test]
    fn a_non_finite_loss_stops_the_run_at_its_step() {
        let dir = temp("nan");
        let mut task = Line { nan_at: Some(4), ..Line::new(10) };
        let err = run(&mut task, &Device::flex().autodiff(), Run::new(&dir)).unwrap_err();
        assert!(matches!(err, TrainError::Diverged { step: 4, .. }), "{err}");
        assert!(err.to_string().contains("lower the learning rate"));
        std::fs::remove_dir_all(dir).ok();
    }
}
