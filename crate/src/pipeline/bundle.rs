//! A model bundle: the files the page serves and the CLI reads, listed with
//! their sizes and SHA-256 in `model.json`, so corrupt, truncated or foreign
//! files are refused with a message before any tensor is built.
//!
//! ```text
//! model.json                     this manifest
//! vae.safetensors, denoiser.safetensors          weights files (crate::store layout)
//! Mean.npy, Std.npy              feature statistics of the training set
//! text-encoder.json, text-encoder.f16.safetensors, tokenizer.json   (the text encoder's own manifest)
//! ```

use super::{Limits, Salad, SaladError};
use crate::data::npy;
use crate::denoiser::Denoiser;
use crate::diffusion::NoiseSchedule;
use crate::motion::normalize::Normalizer;
use crate::text::weights::{sha256_hex, MANIFEST_FILE, TOKENIZER_FILE, WEIGHTS_F16_FILE};
use crate::text::TextEncoder;
use crate::vae::Vae;
use burn::tensor::Device;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet};

/// 2: the weights as plain safetensors (`vae.safetensors`, `denoiser.safetensors`; 1 had `.bin` files).
pub const BUNDLE_FORMAT: u32 = 2;
/// What every bundle's weights carry from the shared data they are trained on.
pub const WEIGHTS_LICENSE: &str = "Non-commercial use only. Trained on the Bandai Namco Research Motion Dataset \
(CC BY-NC 4.0), CMU Graphics Lab Motion Capture Database data (mocap.cs.cmu.edu; created with funding from NSF \
EIA-0196217) and, where the training data included them, HDM05 clips (CC BY-SA 3.0, Mueller et al. 2007). \
See the model card.";
pub const BUNDLE_MANIFEST: &str = "model.json";
/// Files every bundle has besides the manifest.
pub const BUNDLE_FILES: [&str; 7] =
    ["vae.safetensors", "denoiser.safetensors", "Mean.npy", "Std.npy", MANIFEST_FILE, WEIGHTS_F16_FILE, TOKENIZER_FILE];

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FileEntry {
    pub bytes: u64,
    pub sha256: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BundleManifest {
    pub format: u32,
    /// Free-form description: preset, training steps, data.
    pub description: String,
    /// The terms the weights carry from their training data (bundles written before
    /// this field existed read as empty).
    #[serde(default)]
    pub license: String,
    pub limits: Limits,
    pub files: BTreeMap<String, FileEntry>,
}

fn arg(m: String) -> SaladError {
    SaladError::Argument(m)
}

impl BundleManifest {
    pub fn describe(files: &BTreeMap<String, Vec<u8>>, description: &str, limits: Limits) -> Self {
        let files = files
            .iter()
            .filter(|(n, _)| n.as_str() != BUNDLE_MANIFEST)
            .map(|(n, b)| (n.clone(), FileEntry { bytes: b.len() as u64, sha256: sha256_hex(b) }))
            .collect();
        BundleManifest {
            format: BUNDLE_FORMAT,
            description: description.into(),
            license: WEIGHTS_LICENSE.into(),
            limits,
            files,
        }
    }

    pub fn from_json(bytes: &[u8]) -> Result<Self, SaladError> {
        let m: BundleManifest = serde_json::from_slice(bytes)
            .map_err(|e| arg(format!("{BUNDLE_MANIFEST} is not a model manifest: {e}")))?;
        if m.format != BUNDLE_FORMAT {
            return Err(arg(format!(
                "the model files are of format {}; this version reads format {BUNDLE_FORMAT} (write the bundle again: salad bundle)",
                m.format
            )));
        }
        Ok(m)
    }

    fn entry(&self, name: &str) -> Result<&FileEntry, SaladError> {
        self.files.get(name).ok_or_else(|| arg(format!("{BUNDLE_MANIFEST} does not list {name}")))
    }

    /// The size of one file (a cut download), without hashing it.
    pub fn verify_size(&self, name: &str, bytes: &[u8]) -> Result<(), SaladError> {
        let e = self.entry(name)?;
        if e.bytes != bytes.len() as u64 {
            return Err(arg(format!(
                "{name} has {} bytes, the manifest says {} (truncated or a different file)",
                bytes.len(),
                e.bytes
            )));
        }
        Ok(())
    }

    /// Size and checksum of one file.
    pub fn verify(&self, name: &str, bytes: &[u8]) -> Result<(), SaladError> {
        self.verify_size(name, bytes)?;
        if self.entry(name)?.sha256 != sha256_hex(bytes) {
            return Err(arg(format!("{name} is corrupt: its SHA-256 does not match the manifest")));
        }
        Ok(())
    }
}

impl Salad {
    /// Build the model from the bundle's files (name → bytes), all verified first.
    pub fn from_files(files: &BTreeMap<String, Vec<u8>>, device: &Device) -> Result<Salad, SaladError> {
        Self::from_checked_files(files, &BTreeSet::new(), device)
    }

    /// As [`Salad::from_files`], but the files named in `checked` already had their
    /// SHA-256 compared with this manifest's by the caller (the browser's loader,
    /// with the platform's hash): only their sizes are checked here. Every file is
    /// hashed once either way.
    pub fn from_checked_files(
        files: &BTreeMap<String, Vec<u8>>,
        checked: &BTreeSet<String>,
        device: &Device,
    ) -> Result<Salad, SaladError> {
        let get =
            |n: &str| files.get(n).map(Vec::as_slice).ok_or_else(|| arg(format!("the model file {n} is missing")));
        let manifest = BundleManifest::from_json(get(BUNDLE_MANIFEST)?)?;
        for n in BUNDLE_FILES {
            if checked.contains(n) {
                manifest.verify_size(n, get(n)?)?;
            } else {
                manifest.verify(n, get(n)?)?;
            }
        }
        let vae = Vae::load_bytes(get("vae.safetensors")?, device)?;
        let (denoiser, dcfg) =
            Denoiser::load_bytes(get("denoiser.safetensors")?, device).map_err(|e| arg(e.to_string()))?;
        if dcfg.latent_dim != vae.config.latent_dim {
            return Err(arg(format!(
                "the denoiser expects {}-channel latents, the VAE makes {}",
                dcfg.latent_dim, vae.config.latent_dim
            )));
        }
        let mean = npy::read_bytes(get("Mean.npy")?).map_err(|e| arg(format!("Mean.npy: {e}")))?;
        let std = npy::read_bytes(get("Std.npy")?).map_err(|e| arg(format!("Std.npy: {e}")))?;
        let normalizer = Normalizer::new(mean.data, std.data).map_err(|e| arg(e.to_string()))?;
        if normalizer.dim() != vae.feature_dim() {
            return Err(arg(format!("Mean/Std have {} channels, the VAE {}", normalizer.dim(), vae.feature_dim())));
        }
        let text = TextEncoder::from_checked_bytes(
            get(MANIFEST_FILE)?,
            get(WEIGHTS_F16_FILE)?,
            get(TOKENIZER_FILE)?,
            &manifest.entry(WEIGHTS_F16_FILE)?.sha256,
            &manifest.entry(TOKENIZER_FILE)?.sha256,
            device,
        )?;
        if text.hidden_size() != dcfg.text_dim {
            return Err(arg(format!(
                "the denoiser reads {}-wide text features, the encoder gives {}",
                dcfg.text_dim,
                text.hidden_size()
            )));
        }
        Ok(Salad {
            vae,
            denoiser,
            text,
            normalizer,
            schedule: NoiseSchedule::salad(),
            limits: manifest.limits,
            foot_lock: true,
        })
    }

    /// Read a bundle folder.
    #[cfg(not(target_arch = "wasm32"))]
    pub fn load_dir(dir: &std::path::Path, device: &Device) -> Result<Salad, SaladError> {
        let mut files = BTreeMap::new();
        for n in std::iter::once(BUNDLE_MANIFEST).chain(BUNDLE_FILES) {
            let p = dir.join(n);
            let b = std::fs::read(&p).map_err(|e| arg(format!("{}: {e}", p.display())))?;
            files.insert(n.to_string(), b);
        }
        Self::from_files(&files, device)
    }
}

/// Write a bundle folder from its files (the manifest is made here).
#[cfg(not(target_arch = "wasm32"))]
pub fn write_bundle(
    dir: &std::path::Path,
    mut files: BTreeMap<String, Vec<u8>>,
    description: &str,
    limits: Limits,
) -> Result<(), SaladError> {
    let file = |path: std::path::PathBuf| move |e: std::io::Error| SaladError::File { path, message: e.to_string() };
    std::fs::create_dir_all(dir).map_err(file(dir.into()))?;
    let manifest = BundleManifest::describe(&files, description, limits);
    files.insert(BUNDLE_MANIFEST.into(), serde_json::to_vec_pretty(&manifest).expect("a manifest serialises"));
    for (n, b) in &files {
        std::fs::write(dir.join(n), b).map_err(file(dir.join(n)))?;
    }
    Ok(())
}
