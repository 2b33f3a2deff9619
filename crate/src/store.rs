//! Self-describing weights files: a magic tag, a format version, the model's
//! config as JSON, then burn's parameter record. One file rebuilds a model,
//! natively and in the browser.
//!
//! Layout (little-endian): magic (8 bytes), version (u32), JSON length (u32),
//! JSON, record bytes.

use serde::{de::DeserializeOwned, Serialize};

/// What was wrong with a weights file; `what` names its kind (VAE, denoiser, evaluator).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StoreError {
    #[error("not a {what} weights file (bad magic number)")]
    Magic { what: String },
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

/// Pack a config and a parameter record.
pub fn pack(magic: &[u8; 8], version: u32, config: &impl Serialize, record: &[u8]) -> Result<Vec<u8>, StoreError> {
    let json = serde_json::to_vec(config).map_err(|e| StoreError::Write(e.to_string()))?;
    let mut out = Vec::with_capacity(16 + json.len() + record.len());
    out.extend_from_slice(magic);
    out.extend_from_slice(&version.to_le_bytes());
    out.extend_from_slice(&(json.len() as u32).to_le_bytes());
    out.extend_from_slice(&json);
    out.extend_from_slice(record);
    Ok(out)
}

/// Split a file made by [`pack`] into its config and record, checking the
/// tag and version; `what` names the file kind in errors.
pub fn unpack<'a, C: DeserializeOwned>(
    magic: &[u8; 8],
    version: u32,
    bytes: &'a [u8],
    what: &str,
) -> Result<(C, &'a [u8]), StoreError> {
    let what = what.to_string();
    if bytes.len() < 16 || &bytes[..8] != magic {
        return Err(StoreError::Magic { what });
    }
    let found = u32::from_le_bytes(bytes[8..12].try_into().unwrap());
    if found != version {
        return Err(StoreError::Version { what, found, expected: version });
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

/// A model's parameters as safetensors bytes, floats cast to `dtype`
/// (`F32` for training runs, `F16` for the shipped weights: half the bytes).
/// The same parameters give the same bytes: burn's three default metadata
/// entries come out in a random (HashMap) order, so there is one entry instead.
pub fn params_to_bytes<M: burn_store::ModuleSnapshot>(
    model: &M,
    dtype: burn::tensor::DType,
) -> Result<Vec<u8>, StoreError> {
    let mut store = burn_store::SafetensorsStore::from_bytes(None)
        .clear_metadata()
        .metadata("producer", concat!("salad-web ", env!("CARGO_PKG_VERSION"), " (burn-store)"))
        .with_to_adapter(burn_store::FloatCastAdapter::to(dtype));
    model.save_into(&mut store).map_err(|e| StoreError::Write(e.to_string()))?;
    store.get_bytes().map_err(|e| StoreError::Write(e.to_string()))
}

/// Loads parameters written by [`params_to_bytes`] (any float dtype) into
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
