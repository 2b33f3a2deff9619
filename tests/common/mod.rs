//! What the integration tests share: finding the shared motion capture
//! (`../shared/data`, or `SALAD_SHARED_DATA`) and other inputs a clone may lack.
//!
//! Outside CI a test whose input is missing prints one line saying what it
//! needs and passes without checking; with `CI` set (as `.ci/run` runs) a
//! missing input fails the test, so CI cannot skip silently.
#![allow(dead_code)]

pub mod mocap_tree;

use std::path::PathBuf;

/// The shared data folder.
pub fn shared_dir() -> PathBuf {
    std::env::var("SALAD_SHARED_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|_| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data"))
}

/// `path` if it exists; otherwise `None` after saying what is missing
/// (a failure under `CI`).
pub fn optional(path: PathBuf, what: &str) -> Option<PathBuf> {
    if path.exists() {
        return Some(path);
    }
    let line = format!("skipped: {} is missing ({what})", path.display());
    if std::env::var_os("CI").is_some() {
        panic!("{line}; CI must have it");
    }
    // Straight to stderr, past the test harness's capture, once per input and test binary.
    static SAID: std::sync::Mutex<Vec<PathBuf>> = std::sync::Mutex::new(Vec::new());
    let mut said = SAID.lock().unwrap_or_else(|e| e.into_inner());
    if !said.contains(&path) {
        use std::io::Write;
        let _ =
            writeln!(std::io::stderr(), "{line}: tests of {} that need it pass unchecked", env!("CARGO_CRATE_NAME"));
        said.push(path);
    }
    None
}

/// The shared data folder, if this clone has it (see [`optional`]).
pub fn shared_data() -> Option<PathBuf> {
    shared_file("")
}

/// A file of the shared data, if this clone has it (see [`optional`]).
pub fn shared_file(rel: &str) -> Option<PathBuf> {
    optional(shared_dir().join(rel), "the shared motion capture: ../shared/data or SALAD_SHARED_DATA")
}

/// The float32 text encoder that `scripts/text-encoder/setup.sh` puts in
/// `build/text-encoder` (see [`optional`]).
pub fn text_encoder() -> Option<PathBuf> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../build/text-encoder");
    optional(dir.join("tokenizer.json"), "the text encoder: run scripts/text-encoder/setup.sh").map(|_| dir)
}
