//! Training checkpoints: everything a resumed run needs to go on where the
//! interrupted one stopped.
//!
//! ```text
//! out_dir/checkpoint/model.bpk    parameters (burnpack record, with parameter ids)
//! out_dir/checkpoint/optim.bpk    AdamW moments and step counts (keyed by those ids)
//! out_dir/checkpoint/state.json   step, data RNG state, configs, best validation score
//! ```
//!
//! A checkpoint is written to `checkpoint.tmp/` and swapped in by renames,
//! so an interruption leaves either the old or the new one
//! (`checkpoint.old/` is read when `checkpoint/` is missing).

use std::fs;
use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::optim::ModuleOptimizer;
use burn::store::ModuleRecord;
use burn::tensor::Bytes;
use rand::rngs::ChaCha8Rng;
use rand::SeedableRng;
use serde::{Deserialize, Serialize};

use super::{io, TrainError};

/// A ChaCha8 stream position, in JSON-safe form.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RngState {
    pub seed: [u8; 32],
    pub stream: u64,
    /// u128 as a decimal string (JSON numbers stop at 2^53).
    pub word_pos: String,
}

impl RngState {
    pub fn of(rng: &ChaCha8Rng) -> Self {
        RngState { seed: rng.get_seed(), stream: rng.get_stream(), word_pos: rng.get_word_pos().to_string() }
    }

    /// The generator again; an error if `word_pos` is not a number.
    pub fn restore(&self) -> Result<ChaCha8Rng, std::num::ParseIntError> {
        let pos: u128 = self.word_pos.parse()?;
        let mut rng = ChaCha8Rng::from_seed(self.seed);
        rng.set_stream(self.stream);
        rng.set_word_pos(pos);
        Ok(rng)
    }
}

/// The small part of a checkpoint.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunState {
    /// Optimizer steps done.
    pub step: usize,
    pub rng: RngState,
    /// The model's architecture (its config as JSON): a resumed run must ask for the same.
    #[serde(alias = "vae", alias = "denoiser")]
    pub model: serde_json::Value,
    /// The training configuration of the run, as JSON (for the record).
    #[serde(default)]
    pub train_config: serde_json::Value,
    /// The best validation score so far (lower is better).
    #[serde(alias = "best_mpjpe_mm", default)]
    pub best_val: Option<f64>,
    /// Training time so far, over the first run and every resume.
    pub elapsed_s: f64,
}

fn dir(out_dir: &Path, name: &str) -> PathBuf {
    out_dir.join(name)
}

/// Writes a checkpoint of `model`, `optim` and `state` into `out_dir`.
pub fn save<M: Module>(out_dir: &Path, model: &M, optim: &ModuleOptimizer, state: &RunState) -> Result<(), TrainError> {
    let (tmp, cur, old) = (dir(out_dir, "checkpoint.tmp"), dir(out_dir, "checkpoint"), dir(out_dir, "checkpoint.old"));
    let ckpt = |message: String| TrainError::Checkpoint { path: tmp.clone(), message };
    if tmp.exists() {
        fs::remove_dir_all(&tmp).map_err(io(&tmp))?;
    }
    fs::create_dir_all(&tmp).map_err(io(&tmp))?;
    let model_bytes = model.clone().into_record().into_bytes().map_err(|e| ckpt(format!("model record: {e}")))?;
    fs::write(tmp.join("model.bpk"), &*model_bytes).map_err(io(&tmp))?;
    let optim_bytes = optim.into_bytes().map_err(|e| ckpt(format!("optimizer record: {e}")))?;
    fs::write(tmp.join("optim.bpk"), &*optim_bytes).map_err(io(&tmp))?;
    let json = serde_json::to_vec_pretty(state).expect("a run state serialises");
    fs::write(tmp.join("state.json"), json).map_err(io(&tmp))?;
    if old.exists() {
        fs::remove_dir_all(&old).map_err(io(&old))?;
    }
    if cur.exists() {
        fs::rename(&cur, &old).map_err(io(&cur))?;
    }
    fs::rename(&tmp, &cur).map_err(io(&tmp))?;
    if old.exists() {
        fs::remove_dir_all(&old).map_err(io(&old))?;
    }
    Ok(())
}

/// A loaded checkpoint.
pub struct Loaded<M> {
    pub model: M,
    pub optim: ModuleOptimizer,
    pub state: RunState,
}

/// Reads the checkpoint in `out_dir`, if there is one: its state, then the
/// parameters into the module `blank(state)` makes (of the state's
/// architecture), and the saved moments into `optim`, a fresh optimizer of
/// the right kind.
pub fn load<M: Module>(
    out_dir: &Path,
    optim: ModuleOptimizer,
    blank: impl FnOnce(&RunState) -> Result<M, TrainError>,
) -> Result<Option<Loaded<M>>, TrainError> {
    let cur = dir(out_dir, "checkpoint");
    let old = dir(out_dir, "checkpoint.old");
    let d = if cur.join("state.json").exists() {
        cur
    } else if old.join("state.json").exists() {
        old
    } else {
        return Ok(None);
    };
    let read = |name: &str| fs::read(d.join(name)).map_err(io(&d.join(name)));
    let ckpt = |message: String| TrainError::Checkpoint { path: d.clone(), message };
    let state: RunState =
        serde_json::from_slice(&read("state.json")?).map_err(|e| ckpt(format!("corrupt state: {e}")))?;
    let record = ModuleRecord::from_bytes(Bytes::from_bytes_vec(read("model.bpk")?))
        .map_err(|e| ckpt(format!("corrupt model record: {e}")))?;
    let model = blank(&state)?.try_load_record(record).map_err(|e| ckpt(format!("model record does not fit: {e}")))?;
    let optim = optim
        .from_bytes(Bytes::from_bytes_vec(read("optim.bpk")?))
        .map_err(|e| ckpt(format!("corrupt optimizer record: {e}")))?;
    Ok(Some(Loaded { model, optim, state }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::RngExt;

    #[test]
    fn rng_state_roundtrips() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for _ in 0..1001 {
            let _: u32 = rng.random();
        }
        let state = RngState::of(&rng);
        let json = serde_json::to_string(&state).unwrap();
        let mut back = serde_json::from_str::<RngState>(&json).unwrap().restore().unwrap();
        let a: Vec<u64> = (0..10).map(|_| rng.random()).collect();
        let b: Vec<u64> = (0..10).map(|_| back.random()).collect();
        assert_eq!(a, b);
    }
}
