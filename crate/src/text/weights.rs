//! Weights of the text encoder: loading a Hugging Face BERT safetensors file
//! (float32 or float16) into [`Bert`] through burn-store, and converting the
//! float32 original into the half-precision file the web page serves, with a
//! JSON manifest holding SHA-256 checksums that the loader verifies.
//!
//! Served files (written by [`convert_weights`]):
//! - `text-encoder.f16.safetensors`: the 101 BERT tensors in F16, Hugging Face names,
//!   without the pooler (unused) and `position_ids` (a constant);
//! - `tokenizer.json`: copied unchanged (full 30,522-piece vocabulary);
//! - `text-encoder.json`: the [`Manifest`].

use std::borrow::Cow;
use std::collections::BTreeMap;

use burn::module::Module;
use burn::tensor::{DType, Device};
use burn_store::{
    FloatCastAdapter, KeyRemapper, ModuleAdapter, ModuleSnapshot, PyTorchToBurnAdapter, SafetensorsStore,
};
use half::f16;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use super::bert::{Bert, BertConfig};
use super::safetensors::{f32s, SafeTensors, TensorOut};
use super::{TextError, MAX_TOKENS};

pub const WEIGHTS_F16_FILE: &str = "text-encoder.f16.safetensors";
pub const TOKENIZER_FILE: &str = "tokenizer.json";
pub const MANIFEST_FILE: &str = "text-encoder.json";
/// The original float32 weights as `scripts/text-encoder/setup.sh` unpacks them.
pub const WEIGHTS_F32_FILE: &str = "model.safetensors";
pub const MANIFEST_FORMAT: u32 = 1;

/// Hugging Face names → [`Bert`]'s parameter paths (applied in order).
const REMAP: &[(&str, &str)] = &[
    (r"^encoder\.layer\.", "layers."),
    (r"\.attention\.self\.", ".attention."),
    (r"\.attention\.output\.dense\.", ".attention.output."),
    (r"\.attention\.output\.LayerNorm\.", ".attention.norm."),
    (r"\.intermediate\.dense\.", ".intermediate."),
    (r"^(layers\.\d+)\.output\.dense\.", "$1.output."),
    (r"^(layers\.\d+)\.output\.LayerNorm\.", "$1.norm."),
    (r"^embeddings\.LayerNorm\.", "embeddings.layer_norm."),
];

/// Tensors of a BERT checkpoint that the encoder does not use.
fn is_unused(name: &str) -> bool {
    name.starts_with("pooler.") || name == "embeddings.position_ids"
}

/// The Hugging Face tensor names and shapes a [`BertConfig`] needs, in file order.
pub fn expected_tensors(c: &BertConfig) -> Vec<(String, Vec<usize>)> {
    let (h, f) = (c.hidden_size, c.intermediate_size);
    let mut out = vec![
        ("embeddings.word_embeddings.weight".to_string(), vec![c.vocab_size, h]),
        ("embeddings.position_embeddings.weight".to_string(), vec![c.max_position_embeddings, h]),
        ("embeddings.token_type_embeddings.weight".to_string(), vec![c.type_vocab_size, h]),
        ("embeddings.LayerNorm.weight".to_string(), vec![h]),
        ("embeddings.LayerNorm.bias".to_string(), vec![h]),
    ];
    for i in 0..c.num_layers {
        let p = format!("encoder.layer.{i}");
        for (name, shape) in [
            ("attention.self.query.weight", vec![h, h]),
            ("attention.self.query.bias", vec![h]),
            ("attention.self.key.weight", vec![h, h]),
            ("attention.self.key.bias", vec![h]),
            ("attention.self.value.weight", vec![h, h]),
            ("attention.self.value.bias", vec![h]),
            ("attention.output.dense.weight", vec![h, h]),
            ("attention.output.dense.bias", vec![h]),
            ("attention.output.LayerNorm.weight", vec![h]),
            ("attention.output.LayerNorm.bias", vec![h]),
            ("intermediate.dense.weight", vec![f, h]),
            ("intermediate.dense.bias", vec![f]),
            ("output.dense.weight", vec![h, f]),
            ("output.dense.bias", vec![h]),
            ("output.LayerNorm.weight", vec![h]),
            ("output.LayerNorm.bias", vec![h]),
        ] {
            out.push((format!("{p}.{name}"), shape));
        }
    }
    out
}

/// Checks that a safetensors file holds exactly the tensors `config` needs
/// (besides the known unused ones), with the right shapes and float dtypes.
fn check(st: &SafeTensors<'_>, config: &BertConfig) -> Result<(), TextError> {
    let expected = expected_tensors(config);
    for (name, shape) in &expected {
        let t = st.info(name).map_err(|_| {
            TextError::Weights(format!("tensor '{name}' is missing: not a {}-layer BERT checkpoint", config.num_layers))
        })?;
        if &t.shape != shape {
            return Err(TextError::Weights(format!(
                "tensor '{name}' is {:?}, the encoder config expects {shape:?}",
                t.shape
            )));
        }
        if !matches!(t.dtype.as_str(), "F32" | "F16" | "BF16") {
            return Err(TextError::Weights(format!("tensor '{name}' is {}, expected a float dtype", t.dtype)));
        }
    }
    let known: std::collections::HashSet<&str> = expected.iter().map(|(n, _)| n.as_str()).collect();
    if let Some(extra) = st.tensors.keys().find(|n| !known.contains(n.as_str()) && !is_unused(n)) {
        return Err(TextError::Weights(format!(
            "unexpected tensor '{extra}': the file does not match the encoder config"
        )));
    }
    Ok(())
}

/// Loads BERT weights (Hugging Face names, F32, F16 or BF16) from safetensors
/// bytes onto `device`, as float32 parameters.
pub fn load_bert(bytes: &[u8], config: &BertConfig, device: &Device) -> Result<Bert, TextError> {
    check(&SafeTensors::parse(bytes)?, config)?;
    let remap = KeyRemapper::from_patterns(REMAP.to_vec()).expect("the remapping patterns are valid regexes");
    // PyTorch → burn: Linear weights transposed, LayerNorm weight/bias → gamma/beta;
    // then every float tensor cast to F32 (ndarray has no F16 kernels).
    let adapter = PyTorchToBurnAdapter.chain(FloatCastAdapter::to(DType::F32));
    let mut store = SafetensorsStore::from_bytes(Some(bytes.to_vec())).remap(remap).with_from_adapter(adapter);
    let mut bert = config.init(device);
    let result = bert
        .load_from(&mut store)
        .map_err(|e| TextError::Weights(format!("the weights do not fit the encoder: {e}")))?;
    if !result.errors.is_empty() {
        return Err(TextError::Weights(format!("the weights do not fit the encoder: {:?}", result.errors)));
    }
    // Every parameter must have come from the file (no silent random init).
    let params = bert.num_params();
    let expected: usize = expected_tensors(config).iter().map(|(_, s)| s.iter().product::<usize>()).sum();
    if params != expected || result.applied.len() != expected_tensors(config).len() {
        return Err(TextError::Weights(format!(
            "loaded {} of {} tensors ({params} parameters, expected {expected})",
            result.applied.len(),
            expected_tensors(config).len()
        )));
    }
    Ok(bert)
}

/// Lower-case hex SHA-256 of `bytes`.
pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

/// A served file: name, size and checksum.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FileEntry {
    pub file: String,
    pub bytes: u64,
    pub sha256: String,
}

impl FileEntry {
    pub fn of(file: &str, bytes: &[u8]) -> Self {
        FileEntry { file: file.to_string(), bytes: bytes.len() as u64, sha256: sha256_hex(bytes) }
    }

    /// Errors unless `bytes` is this file: size first (a cut download), then the hash.
    pub fn verify(&self, bytes: &[u8]) -> Result<(), TextError> {
        if bytes.len() as u64 != self.bytes {
            return Err(TextError::Checksum(format!(
                "{}: {} bytes, the manifest says {} (truncated or wrong file)",
                self.file,
                bytes.len(),
                self.bytes
            )));
        }
        let found = sha256_hex(bytes);
        if found != self.sha256 {
            return Err(TextError::Checksum(format!(
                "{}: SHA-256 {found}, the manifest says {}",
                self.file, self.sha256
            )));
        }
        Ok(())
    }
}

/// `text-encoder.json`: what the page downloads and how to check it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub format: u32,
    pub model: String,
    pub license: String,
    /// Element type of the weights file ("F16").
    pub dtype: String,
    pub max_tokens: usize,
    pub config: BertConfig,
    pub weights: FileEntry,
    pub tokenizer: FileEntry,
}

impl Manifest {
    pub fn from_json(bytes: &[u8]) -> Result<Self, TextError> {
        let m: Manifest = serde_json::from_slice(bytes).map_err(|e| TextError::Manifest(e.to_string()))?;
        if m.format != MANIFEST_FORMAT {
            return Err(TextError::Manifest(format!("format {}, this build reads format {MANIFEST_FORMAT}", m.format)));
        }
        Ok(m)
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("the manifest serialises")
    }

    /// Checks both files against their checksums.
    pub fn verify(&self, weights: &[u8], tokenizer_json: &[u8]) -> Result<(), TextError> {
        self.weights.verify(weights)?;
        self.tokenizer.verify(tokenizer_json)
    }
}

/// Converts float32 BERT safetensors to float16 (round to nearest even), keeping
/// only the tensors `config` needs. Errors on a value outside f16's range.
pub fn to_f16_safetensors(bytes: &[u8], config: &BertConfig) -> Result<Vec<u8>, TextError> {
    let st = SafeTensors::parse(bytes)?;
    check(&st, config)?;
    let mut out = Vec::new();
    for (name, shape) in expected_tensors(config) {
        let info = st.info(&name)?;
        let raw = st.bytes(&name).expect("checked above");
        let values: Vec<f32> = match info.dtype.as_str() {
            "F32" => f32s(raw),
            "F16" => raw.chunks_exact(2).map(|c| f16::from_le_bytes([c[0], c[1]]).to_f32()).collect(),
            _ => raw.chunks_exact(2).map(|c| half::bf16::from_le_bytes([c[0], c[1]]).to_f32()).collect(),
        };
        if let Some(v) = values.iter().find(|v| v.abs() > f16::MAX.to_f32()) {
            return Err(TextError::Weights(format!("tensor '{name}' holds {v}, beyond float16's range")));
        }
        let data: Vec<u8> = values.iter().flat_map(|&v| f16::from_f32(v).to_le_bytes()).collect();
        out.push(TensorOut { name, dtype: "F16", shape, data: Cow::Owned(data) });
    }
    let metadata = BTreeMap::from([
        ("format".to_string(), "pt".to_string()),
        ("model".to_string(), "all-MiniLM-L6-v2".to_string()),
        ("producer".to_string(), "salad text::convert_weights".to_string()),
        ("source_sha256".to_string(), sha256_hex(bytes)),
    ]);
    Ok(super::safetensors::write(&out, &metadata))
}

/// The served files from the float32 original: (F16 weights, manifest). The
/// tokenizer is served as it is.
pub fn convert_weights_bytes(weights_f32: &[u8], tokenizer_json: &[u8]) -> Result<(Vec<u8>, Manifest), TextError> {
    super::TextTokenizer::from_bytes(tokenizer_json)?; // refuse to publish a broken tokenizer
    let config = BertConfig::minilm_l6();
    let weights = to_f16_safetensors(weights_f32, &config)?;
    let manifest = Manifest {
        format: MANIFEST_FORMAT,
        model: "sentence-transformers/all-MiniLM-L6-v2".to_string(),
        license: "Apache-2.0".to_string(),
        dtype: "F16".to_string(),
        max_tokens: MAX_TOKENS,
        config,
        weights: FileEntry::of(WEIGHTS_F16_FILE, &weights),
        tokenizer: FileEntry::of(TOKENIZER_FILE, tokenizer_json),
    };
    Ok((weights, manifest))
}

/// Reads `src_dir/{model.safetensors, tokenizer.json}` (as `scripts/text-encoder/setup.sh`
/// leaves them) and writes `out_dir/{text-encoder.f16.safetensors, tokenizer.json,
/// text-encoder.json}`, each atomically. Returns the manifest.
#[cfg(not(target_arch = "wasm32"))]
pub fn convert_weights(src_dir: &std::path::Path, out_dir: &std::path::Path) -> Result<Manifest, TextError> {
    let read = |name: &str| {
        let p = src_dir.join(name);
        std::fs::read(&p)
            .map_err(|e| TextError::Io(format!("{}: {e} (run scripts/text-encoder/setup.sh)", p.display())))
    };
    let (weights, tokenizer) = (read(WEIGHTS_F32_FILE)?, read(TOKENIZER_FILE)?);
    let (f16_bytes, manifest) = convert_weights_bytes(&weights, &tokenizer)?;
    std::fs::create_dir_all(out_dir).map_err(|e| TextError::Io(format!("{}: {e}", out_dir.display())))?;
    super::write_atomic(&out_dir.join(WEIGHTS_F16_FILE), &f16_bytes)?;
    super::write_atomic(&out_dir.join(TOKENIZER_FILE), &tokenizer)?;
    super::write_atomic(&out_dir.join(MANIFEST_FILE), manifest.to_json().as_bytes())?;
    Ok(manifest)
}
