//! [`TextEncoder`]: tokenizer and BERT together, prompts in, token features out.

use burn::tensor::{Bool, Device, Tensor};

use super::bert::{mean_pool_normalized, pad_batch, Bert, BertConfig};
use super::tokenizer::{TextTokenizer, Tokens};
use super::weights::{load_bert, sha256_hex, Manifest};
use super::TextError;

/// Token features of a batch: SALAD's cross-attention memory.
#[derive(Debug, Clone)]
pub struct TextFeatures {
    /// Last hidden state `[B, L, 384]`, L the longest prompt; padded rows are
    /// finite but meaningless: use `mask`.
    pub hidden: Tensor<3>,
    /// `[B, L]`, true for real tokens (`[CLS]` and `[SEP]` included).
    pub mask: Tensor<2, Bool>,
    /// The tokenization of each prompt (ids, words, token→word alignment).
    pub tokens: Vec<Tokens>,
}

impl TextFeatures {
    /// Mean-pooled, L2-normalised sentence embeddings `[B, 384]`.
    pub fn sentence_embeddings(&self) -> Tensor<2> {
        mean_pool_normalized(self.hidden.clone(), self.mask.clone())
    }

    /// Number of tokens of each prompt.
    pub fn lengths(&self) -> Vec<usize> {
        self.tokens.iter().map(Tokens::len).collect()
    }
}

/// The frozen text encoder: all-MiniLM-L6-v2's tokenizer and BERT on one device.
#[derive(Debug, Clone)]
pub struct TextEncoder {
    tokenizer: TextTokenizer,
    bert: Bert,
    device: Device,
    weights_sha256: String,
}

impl TextEncoder {
    /// From a BERT safetensors file (F32 or F16, Hugging Face names) and a
    /// tokenizer.json, without checksums (e.g. the float32 original).
    pub fn from_bytes(weights: &[u8], tokenizer_json: &[u8], device: &Device) -> Result<Self, TextError> {
        Self::load(BertConfig::minilm_l6(), weights, tokenizer_json, sha256_hex(weights), device)
    }

    /// From the served files: checks both against the manifest's SHA-256 first.
    pub fn from_served_bytes(
        manifest_json: &[u8],
        weights: &[u8],
        tokenizer_json: &[u8],
        device: &Device,
    ) -> Result<Self, TextError> {
        let manifest = Manifest::from_json(manifest_json)?;
        manifest.verify(weights, tokenizer_json)?;
        let sha = manifest.weights.sha256.clone();
        Self::load(manifest.config, weights, tokenizer_json, sha, device)
    }

    /// From served files whose checksums the caller has already checked (a model
    /// bundle's manifest lists the same SHA-256): `weights_sha256` and
    /// `tokenizer_sha256` must be the ones this encoder's manifest names, which
    /// costs a comparison instead of hashing 45 MB again.
    pub fn from_checked_bytes(
        manifest_json: &[u8],
        weights: &[u8],
        tokenizer_json: &[u8],
        weights_sha256: &str,
        tokenizer_sha256: &str,
        device: &Device,
    ) -> Result<Self, TextError> {
        let manifest = Manifest::from_json(manifest_json)?;
        for (e, sha, bytes) in [
            (&manifest.weights, weights_sha256, weights.len()),
            (&manifest.tokenizer, tokenizer_sha256, tokenizer_json.len()),
        ] {
            if e.sha256 != sha || e.bytes != bytes as u64 {
                return Err(TextError::Checksum(format!(
                    "{}: the text encoder's manifest names another file than the model's manifest",
                    e.file
                )));
            }
        }
        Self::load(manifest.config, weights, tokenizer_json, weights_sha256.to_string(), device)
    }

    fn load(
        config: BertConfig,
        weights: &[u8],
        tokenizer_json: &[u8],
        weights_sha256: String,
        device: &Device,
    ) -> Result<Self, TextError> {
        let tokenizer = TextTokenizer::from_bytes(tokenizer_json)?;
        if tokenizer.vocab_size() != config.vocab_size {
            return Err(TextError::Weights(format!(
                "tokenizer has {} pieces, the encoder's vocabulary {}",
                tokenizer.vocab_size(),
                config.vocab_size
            )));
        }
        let bert = load_bert(weights, &config, device)?;
        Ok(TextEncoder { tokenizer, bert, device: device.clone(), weights_sha256 })
    }

    /// From a folder: the served files if `text-encoder.json` is there, otherwise
    /// `model.safetensors` + `tokenizer.json` as `scripts/text-encoder/setup.sh` leaves them.
    #[cfg(not(target_arch = "wasm32"))]
    pub fn from_dir(dir: &std::path::Path, device: &Device) -> Result<Self, TextError> {
        use super::weights::{MANIFEST_FILE, TOKENIZER_FILE, WEIGHTS_F16_FILE, WEIGHTS_F32_FILE};
        let read = |name: &str| {
            let p = dir.join(name);
            std::fs::read(&p).map_err(|e| {
                TextError::Io(format!(
                    "{}: {e}; run scripts/text-encoder/setup.sh to fetch the text encoder",
                    p.display()
                ))
            })
        };
        if dir.join(MANIFEST_FILE).exists() {
            Self::from_served_bytes(&read(MANIFEST_FILE)?, &read(WEIGHTS_F16_FILE)?, &read(TOKENIZER_FILE)?, device)
        } else {
            Self::from_bytes(&read(WEIGHTS_F32_FILE)?, &read(TOKENIZER_FILE)?, device)
        }
    }

    pub fn tokenizer(&self) -> &TextTokenizer {
        &self.tokenizer
    }

    pub fn bert(&self) -> &Bert {
        &self.bert
    }

    pub fn device(&self) -> &Device {
        &self.device
    }

    /// SHA-256 of the weights file this encoder was loaded from (identifies
    /// caches made with it).
    pub fn weights_sha256(&self) -> &str {
        &self.weights_sha256
    }

    /// Hidden size (384).
    pub fn hidden_size(&self) -> usize {
        self.bert.hidden_size()
    }

    /// Encodes one user prompt (see [`TextTokenizer::encode`] for what is refused).
    pub fn encode(&self, prompt: &str) -> Result<TextFeatures, TextError> {
        self.encode_batch(&[prompt])
    }

    /// Encodes user prompts as one padded batch.
    pub fn encode_batch(&self, prompts: &[&str]) -> Result<TextFeatures, TextError> {
        let tokens = prompts.iter().map(|p| self.tokenizer.encode(p)).collect::<Result<Vec<_>, _>>()?;
        self.forward(tokens)
    }

    /// Features of the empty prompt (`[CLS] [SEP]`), for classifier-free guidance.
    pub fn unconditional(&self) -> TextFeatures {
        self.forward(vec![self.tokenizer.unconditional()]).expect("the empty prompt encodes")
    }

    /// Runs BERT over tokenized prompts, right-padding them to the longest.
    pub fn forward(&self, tokens: Vec<Tokens>) -> Result<TextFeatures, TextError> {
        if tokens.is_empty() {
            return Err(TextError::Tokenizer("no prompt to encode".into()));
        }
        let longest = tokens.iter().map(Tokens::len).max().unwrap_or(0);
        if longest > self.bert.max_positions() {
            return Err(TextError::TooManyTokens { found: longest, max: self.bert.max_positions() });
        }
        let rows: Vec<&[u32]> = tokens.iter().map(|t| t.ids.as_slice()).collect();
        let (ids, mask) = pad_batch(&rows, 0, &self.device); // [PAD] is id 0
        let hidden = self.bert.forward(ids, mask.clone());
        Ok(TextFeatures { hidden, mask, tokens })
    }

    /// The sentence embedding of one prompt (384 floats, unit length).
    pub fn sentence_embedding(&self, prompt: &str) -> Result<Vec<f32>, TextError> {
        let e = self.encode(prompt)?.sentence_embeddings();
        e.into_data().try_into_vec_as::<f32>().map_err(|e| TextError::Tokenizer(format!("{e:?}")))
    }
}
