//! The frozen text encoder SALAD conditions on: all-MiniLM-L6-v2 (Apache-2.0;
//! 6 layers, hidden 384, WordPiece vocabulary of 30,522), whose last hidden state,
//! one 384-vector per token, is the denoiser's cross-attention memory.
//!
//! - [`tokenizer`]: prompts → WordPiece ids, mask, token→word alignment; prompt rules;
//! - [`bert`]: the BERT encoder as a burn module (any backend, native or wasm);
//! - [`weights`]: loading safetensors via burn-store, the F16 converter and its manifest;
//! - [`encoder`]: [`TextEncoder`], the two together;
//! - [`cache`]: token features of training captions, computed once, in one file.
//!
//! Everything loads from bytes, so the browser build needs no file system; the
//! helpers that read or write files are native-only. The weights come from
//! `scripts/text-encoder/setup.sh` (into `build/text-encoder/`); nothing is fetched
//! at run time.

pub mod bert;
pub mod cache;
pub mod encoder;
pub mod safetensors;
pub mod tokenizer;
pub mod weights;

pub use bert::{mean_pool_normalized, Bert, BertConfig};
pub use cache::{CacheDType, FeatureCache};
pub use encoder::{TextEncoder, TextFeatures};
pub use tokenizer::{TextTokenizer, Tokens, MAX_TOKENS};
#[cfg(not(target_arch = "wasm32"))]
pub use weights::convert_weights;
pub use weights::{convert_weights_bytes, load_bert, FileEntry, Manifest};

/// Where `scripts/text-encoder/setup.sh` puts the weights, relative to the repository root.
pub const DEFAULT_DIR: &str = "build/text-encoder";

/// Errors of the text encoder.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TextError {
    /// An empty prompt, or one with no word the tokenizer keeps.
    #[error("the prompt is empty: describe a motion, e.g. \"a person walks forward\"")]
    EmptyPrompt,
    #[error("the prompt has {found} tokens ([CLS] and [SEP] included), the limit is {max}: shorten it")]
    TooManyTokens { found: usize, max: usize },
    #[error("tokenizer: {0}")]
    Tokenizer(String),
    #[error("text encoder weights: {0}")]
    Weights(String),
    #[error("text encoder manifest: {0}")]
    Manifest(String),
    #[error("checksum mismatch: {0}")]
    Checksum(String),
    #[error("text feature cache: {0}")]
    Cache(String),
    #[error("{0}")]
    Io(String),
}

/// Writes a file via a temporary sibling and a rename, so a reader never sees half a file.
#[cfg(not(target_arch = "wasm32"))]
pub(crate) fn write_atomic(path: &std::path::Path, bytes: &[u8]) -> Result<(), TextError> {
    let io = |e: std::io::Error| TextError::Io(format!("{}: {e}", path.display()));
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    std::fs::write(&tmp, bytes).map_err(io)?;
    std::fs::rename(&tmp, path).map_err(io)
}
