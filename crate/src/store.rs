//! Self-describing weights files: plain safetensors, the parameters as
//! tensors and, in the header's `__metadata__`, what the file is and the
//! model's config as JSON (`format: "salad-web"`, `kind`, `version`,
//! `config`, `producer`). One file rebuilds a model, natively and in the
//! browser, and any safetensors reader (Python's `safetensors`, Hugging
//! Face's tools) opens it.
//!
//! Files of the container used before 2026-12-21 (a magic tag, a version,
//! the config's JSON, then the same safetensors parameters) are still read.

use serde::{de::DeserializeOwned, Serialize};
use std::collections::BTreeMap;

/// What was wrong with a weights file; `what` names its kind (VAE, denoiser, evaluator).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StoreError {
    #[error("not {what} weights: {why}")]
    Magic { what: String, why: String },
    #[error("{what} weights of format version {found}; this build reads version {expected}")]
    Version { what: String, found: u32, expected: u32 },
    #[error("{what} weights file is truncated ({part})")]
    Truncated { what: String, part: &'static str },
    #[error("{what} weights file has a corrupt config: {message}")]
    Config { what: String, message: String },
    #[error("the weights do not fit this {what}: {message}")]
    Mismatch { what: String, message: String },
    #[error("the {what} parameters are corrupt: {message}")]
    Corrupt { what: String, message: String },
    /// burn-store could not write the parameters.
    #[error("writing parameters: {0}")]
    Write(String),
}

/// A kind of weights file: its name in the metadata and in errors, its
/// format version, and the tag and version of its earlier container.
pub struct Kind {
    pub name: &'static str,
    /// The name in messages ("VAE").
    pub title: &'static str,
    pub version: u32,
    pub legacy_magic: &'static [u8; 8],
    pub legacy_version: u32,
}

/// The `format` entry of every weights file's metadata.
pub const FORMAT: &str = "salad-web";

/// A model's weights file: its parameters cast to `dtype` (`F32` for
/// training runs, `F16` for the shipped weights) with `kind` and `config` in
/// the metadata. The same model gives the same bytes (the header's keys sorted).
pub fn save<M: burn_store::ModuleSnapshot>(
    model: &M,
    kind: &Kind,
    config: &impl Serialize,
    dtype: burn::tensor::DType,
) -> Result<Vec<u8>, StoreError> {
    let json = serde_json::to_string(config).map_err(|e| StoreError::Write(e.to_string()))?;
    let metadata = [
        ("format", FORMAT.to_string()),
        ("kind", kind.name.to_string()),
        ("version", kind.version.to_string()),
        ("config", json),
        ("producer", concat!("salad-web ", env!("CARGO_PKG_VERSION"), " (burn-store)").to_string()),
    ];
    canonical_header(&params_to_bytes(model, dtype, &metadata)?)
}

/// A weights file's config and its parameters (safetensors bytes for
/// [`params_from_bytes`]): this format, or the earlier container.
pub fn open<'a, C: DeserializeOwned>(kind: &Kind, bytes: &'a [u8]) -> Result<(C, &'a [u8]), StoreError> {
    if bytes.starts_with(kind.legacy_magic) {
        return unpack_legacy(kind, bytes);
    }
    let what = kind.title.to_string();
    let (_, meta) = safetensors::SafeTensors::read_metadata(bytes)
        .map_err(|e| StoreError::Magic { what: what.clone(), why: format!("not safetensors: {e}") })?;
    let m = meta.metadata().clone().unwrap_or_default();
    let get = |k: &str| m.get(k).map(String::as_str);
    if get("format") != Some(FORMAT) {
        let why = "a safetensors file without salad-web's metadata".to_string();
        return Err(StoreError::Magic { what, why });
    }
    if get("kind") != Some(kind.name) {
        let why = format!("its metadata says it holds a {}", get("kind").unwrap_or("model of no kind"));
        return Err(StoreError::Magic { what, why });
    }
    let found = get("version").and_then(|v| v.parse().ok()).unwrap_or(0);
    if found != kind.version {
        return Err(StoreError::Version { what, found, expected: kind.version });
    }
    let config = get("config").ok_or_else(|| StoreError::Config { what: what.clone(), message: "no config".into() })?;
    let config = serde_json::from_str(config).map_err(|e| StoreError::Config { what, message: e.to_string() })?;
    Ok((config, bytes))
}

/// The header of safetensors `bytes` written again with its keys (and
/// metadata keys) sorted: burn-store writes them in a random (HashMap) order.
fn canonical_header(bytes: &[u8]) -> Result<Vec<u8>, StoreError> {
    let bad = |m: String| StoreError::Write(format!("reordering the safetensors header: {m}"));
    let n = bytes.get(..8).map(|b| u64::from_le_bytes(b.try_into().unwrap()) as usize).ok_or(bad("short".into()))?;
    let header = bytes.get(8..8 + n).ok_or(bad("truncated".into()))?;
    let mut h: BTreeMap<String, serde_json::Value> = serde_json::from_slice(header).map_err(|e| bad(e.to_string()))?;
    if let Some(m) = h.get_mut("__metadata__") {
        let sorted: BTreeMap<String, serde_json::Value> =
            serde_json::from_value(m.clone()).map_err(|e| bad(e.to_string()))?;
        *m = serde_json::to_value(sorted).map_err(|e| bad(e.to_string()))?;
    }
    let mut json = serde_json::to_vec(&h).map_err(|e| bad(e.to_string()))?;
    // The data stays 8-byte aligned, as safetensors writers keep it.
    json.resize(json.len().div_ceil(8) * 8, b' ');
    let mut out = Vec::with_capacity(8 + json.len() + bytes.len() - 8 - n);
    out.extend_from_slice(&(json.len() as u64).to_le_bytes());
    out.extend_from_slice(&json);
    out.extend_from_slice(&bytes[8 + n..]);
    Ok(out)
}

/// The container before 2026-12-21 (little-endian): magic (8 bytes), version
/// (u32), JSON length (u32), JSON config, safetensors parameters.
fn unpack_legacy<'a, C: DeserializeOwned>(kind: &Kind, bytes: &'a [u8]) -> Result<(C, &'a [u8]), StoreError> {
    let what = kind.title.to_string();
    if bytes.len() < 16 {
        return Err(StoreError::Truncated { what, part: "header cut off" });
    }
    let found = u32::from_le_bytes(bytes[8..12].try_into().unwrap());
    if found != kind.legacy_version {
        return Err(StoreError::Version { what, found, expected: kind.legacy_version });
    }
    let n = u32::from_le_bytes(bytes[12..16].try_into().unwrap()) as usize;
    let Some(json) = bytes.get(16..16 + n) else {
        return Err(StoreError::Truncated { what, part: "config cut off" });
    };
    let config =
        serde_json::from_slice(json).map_err(|e| StoreError::Config { what: what.clone(), message: e.to_string() })?;
    let record = &bytes[16 + n..];
    if record.is_empty() {
        return Err(StoreError::Truncated { what, part: "no parameters" });
    }
    Ok((config, record))
}

/// A file of the earlier container, for the tests that read one.
#[cfg(test)]
pub(crate) fn pack_legacy(kind: &Kind, config: &impl Serialize, record: &[u8]) -> Vec<u8> {
    let json = serde_json::to_vec(config).unwrap();
    let mut out = Vec::with_capacity(16 + json.len() + record.len());
    out.extend_from_slice(kind.legacy_magic);
    out.extend_from_slice(&kind.legacy_version.to_le_bytes());
    out.extend_from_slice(&(json.len() as u32).to_le_bytes());
    out.extend_from_slice(&json);
    out.extend_from_slice(record);
    out
}

/// A model's parameters as safetensors bytes, floats cast to `dtype`, with
/// these metadata entries (burn's defaults cleared).
fn params_to_bytes<M: burn_store::ModuleSnapshot>(
    model: &M,
    dtype: burn::tensor::DType,
    metadata: &[(&str, String)],
) -> Result<Vec<u8>, StoreError> {
    let mut store = burn_store::SafetensorsStore::from_bytes(None).clear_metadata();
    for (k, v) in metadata {
        store = store.metadata(*k, v.clone());
    }
    let mut store = store.with_to_adapter(burn_store::FloatCastAdapter::to(dtype));
    model.save_into(&mut store).map_err(|e| StoreError::Write(e.to_string()))?;
    store.get_bytes().map_err(|e| StoreError::Write(e.to_string()))
}

/// Loads the parameters of a weights file ([`open`]'s; any float dtype) into
/// `model` as float32; every parameter must come from the file and every
/// tensor of the file must be used, so a file of another model is an error.
pub fn params_from_bytes<M: burn_store::ModuleSnapshot>(
    model: &mut M,
    bytes: &[u8],
    what: &str,
) -> Result<(), StoreError> {
    let mut store = burn_store::SafetensorsStore::from_bytes(Some(bytes.to_vec()))
        .with_from_adapter(burn_store::FloatCastAdapter::to(burn::tensor::DType::F32))
        .allow_partial(true);
    let r = model.load_from(&mut store).map_err(|e| {
        let m = e.to_string();
        let short: String = m.chars().take(240).collect();
        let what = what.to_string();
        if m.contains("Mismatch") {
            StoreError::Mismatch { what, message: format!("{short}…") }
        } else {
            StoreError::Corrupt { what, message: short }
        }
    })?;
    if !r.errors.is_empty() || !r.missing.is_empty() || !r.unused.is_empty() {
        let missing: Vec<&str> = r.missing.iter().map(|(p, _)| p.as_str()).collect();
        return Err(StoreError::Mismatch {
            what: what.to_string(),
            message: format!(
                "{} errors {:?}, missing {:?}, unexpected {:?}",
                r.errors.len(),
                r.errors.iter().take(3).map(|e| e.to_string()).collect::<Vec<_>>(),
                missing.iter().take(5).collect::<Vec<_>>(),
                r.unused.iter().take(5).collect::<Vec<_>>()
            ),
        });
    }
    Ok(())
}
