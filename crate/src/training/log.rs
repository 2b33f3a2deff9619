//! A run's `log.jsonl` and its wall-clock checkpoint timer.

use super::{io, TrainError};
use std::path::PathBuf;

/// A run's `log.jsonl`: one JSON object a line. `train` rows carry the steps per
/// second since the previous train row; `val` rows are what the model reports.
pub struct RunLog {
    path: PathBuf,
    file: std::fs::File,
    since: std::time::Instant,
    steps: usize,
}

impl RunLog {
    /// `out_dir/log.jsonl`, appended to (a resumed run) or started afresh.
    pub fn open(out_dir: &std::path::Path, append: bool) -> Result<Self, TrainError> {
        let path = out_dir.join("log.jsonl");
        let file = std::fs::OpenOptions::new()
            .create(true)
            .write(true)
            .append(append)
            .truncate(!append)
            .open(&path)
            .map_err(io(&path))?;
        Ok(RunLog { path, file, since: std::time::Instant::now(), steps: 0 })
    }

    /// One optimiser step done, for the next train row's rate.
    pub fn step(&mut self) {
        self.steps += 1;
    }

    /// A train row: `fields` (step, loss, ...) with `kind` and `steps_per_s` added.
    pub fn train(&mut self, fields: serde_json::Value) -> Result<(), TrainError> {
        let rate = self.steps as f64 / self.since.elapsed().as_secs_f64();
        (self.steps, self.since) = (0, std::time::Instant::now());
        self.write("train", fields, Some(rate))
    }

    /// A validation row: `fields` with `kind` added.
    pub fn val(&mut self, fields: serde_json::Value) -> Result<(), TrainError> {
        self.write("val", fields, None)
    }

    fn write(&mut self, kind: &str, mut fields: serde_json::Value, rate: Option<f64>) -> Result<(), TrainError> {
        use std::io::Write;
        fields["kind"] = kind.into();
        if let Some(r) = rate {
            fields["steps_per_s"] = r.into();
        }
        writeln!(self.file, "{fields}").map_err(io(&self.path))
    }
}

/// Wall-clock checkpoints: due every `minutes`.
pub struct CheckpointClock {
    every_s: f64,
    last: std::time::Instant,
}

impl CheckpointClock {
    pub fn new(minutes: f64) -> Self {
        CheckpointClock { every_s: minutes * 60.0, last: std::time::Instant::now() }
    }

    pub fn due(&self) -> bool {
        self.last.elapsed().as_secs_f64() >= self.every_s
    }

    pub fn restart(&mut self) {
        self.last = std::time::Instant::now();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_log_rows_and_append() {
        let dir = std::env::temp_dir().join(format!("salad-runlog-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut log = RunLog::open(&dir, false).unwrap();
        log.step();
        log.step();
        log.train(serde_json::json!({"step": 2, "loss": 0.5})).unwrap();
        log.val(serde_json::json!({"step": 2, "loss": 0.4})).unwrap();
        drop(log);
        RunLog::open(&dir, true).unwrap().val(serde_json::json!({"step": 3})).unwrap();
        let rows: Vec<serde_json::Value> = std::fs::read_to_string(dir.join("log.jsonl"))
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(rows.len(), 3);
        assert_eq!((rows[0]["kind"].as_str(), rows[0]["step"].as_u64()), (Some("train"), Some(2)));
        assert!(rows[0]["steps_per_s"].as_f64().unwrap() > 0.0);
        assert_eq!(rows[1]["kind"], "val");
        assert!(rows[1].get("steps_per_s").is_none());
        assert_eq!(rows[2]["step"], 3);
        // A fresh run starts the file over.
        drop(RunLog::open(&dir, false).unwrap());
        assert_eq!(std::fs::read_to_string(dir.join("log.jsonl")).unwrap(), "");
        std::fs::remove_dir_all(&dir).unwrap();
        assert!(CheckpointClock::new(0.0).due() && !CheckpointClock::new(1.0).due());
    }
}
