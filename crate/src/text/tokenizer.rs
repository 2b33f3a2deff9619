//! WordPiece tokenization of prompts for all-MiniLM-L6-v2, from its tokenizer.json.
//!
//! The tokenizer.json's own pipeline does the model's preprocessing: the
//! `BertNormalizer` cleans control characters, lower-cases and strips accents
//! ("Café" → "cafe"), splits CJK ideographs into one word each; the
//! `BertPreTokenizer` splits on whitespace and punctuation ("down!" → "down", "!"),
//! which defines the *words*; WordPiece splits words into pieces ("strolls" →
//! "stroll", "##s"); the template adds `[CLS]` … `[SEP]`. A character missing from
//! the vocabulary (most emoji, rare symbols) makes its word `[UNK]`, and so does any
//! word longer than 100 characters (WordPiece's `max_input_chars_per_word`).
//!
//! Its padding and truncation (to 128) are switched off: prompts are checked
//! against [`MAX_TOKENS`] instead, and batches are padded by the encoder.

use tokenizers::Tokenizer;

use super::TextError;

/// Token budget of a prompt, `[CLS]` and `[SEP]` included (as CLIP's in SALAD).
pub const MAX_TOKENS: usize = 77;

/// A tokenized prompt.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Tokens {
    /// The prompt as given.
    pub text: String,
    /// WordPiece ids, `[CLS]` first and `[SEP]` last.
    pub ids: Vec<u32>,
    /// 1 for every token (a single prompt has no padding; batches pad later).
    pub attention_mask: Vec<u32>,
    /// The pieces, e.g. `["[CLS]", "stroll", "##s", "[SEP]"]`.
    pub tokens: Vec<String>,
    /// For every token, the index into `words` it belongs to; `None` for `[CLS]`/`[SEP]`.
    pub word_ids: Vec<Option<u32>>,
    /// The words as they appear in `text` (original case), punctuation marks included.
    pub words: Vec<String>,
}

impl Tokens {
    /// Number of tokens, specials included.
    pub fn len(&self) -> usize {
        self.ids.len()
    }

    /// Never true: there are always `[CLS]` and `[SEP]`.
    pub fn is_empty(&self) -> bool {
        self.ids.is_empty()
    }

    /// Token positions of word `word` (what editing selects: a word, not a piece).
    pub fn tokens_of_word(&self, word: usize) -> Vec<usize> {
        let w = Some(word as u32);
        (0..self.len()).filter(|&i| self.word_ids[i] == w).collect()
    }
}

/// The all-MiniLM WordPiece tokenizer, with the prompt rules of this project.
#[derive(Clone)]
pub struct TextTokenizer {
    inner: Tokenizer,
    cls: u32,
    sep: u32,
}

impl std::fmt::Debug for TextTokenizer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "TextTokenizer(vocab {})", self.vocab_size())
    }
}

impl TextTokenizer {
    /// Loads a tokenizer.json (the bytes: no file access, so it works in the browser).
    pub fn from_bytes(json: &[u8]) -> Result<Self, TextError> {
        let mut inner =
            Tokenizer::from_bytes(json).map_err(|e| TextError::Tokenizer(format!("bad tokenizer.json: {e}")))?;
        inner.with_padding(None);
        inner.with_truncation(None).map_err(|e| TextError::Tokenizer(e.to_string()))?;
        let id = |t: &str| {
            inner.token_to_id(t).ok_or_else(|| TextError::Tokenizer(format!("tokenizer.json has no {t} token")))
        };
        let (cls, sep) = (id("[CLS]")?, id("[SEP]")?);
        Ok(TextTokenizer { inner, cls, sep })
    }

    #[cfg(not(target_arch = "wasm32"))]
    pub fn from_file(path: &std::path::Path) -> Result<Self, TextError> {
        let bytes = std::fs::read(path).map_err(|e| TextError::Io(format!("{}: {e}", path.display())))?;
        Self::from_bytes(&bytes)
    }

    pub fn vocab_size(&self) -> usize {
        self.inner.get_vocab_size(true)
    }

    /// Tokenizes a user's prompt. Errors: an empty prompt, or one with no token
    /// besides `[CLS]`/`[SEP]` (whitespace, control characters), and a prompt of
    /// more than [`MAX_TOKENS`] tokens (the message says how many it has).
    pub fn encode(&self, prompt: &str) -> Result<Tokens, TextError> {
        if prompt.trim().is_empty() {
            return Err(TextError::EmptyPrompt);
        }
        let tokens = self.encode_any(prompt)?;
        if tokens.len() <= 2 {
            return Err(TextError::EmptyPrompt);
        }
        if tokens.len() > MAX_TOKENS {
            return Err(TextError::TooManyTokens { found: tokens.len(), max: MAX_TOKENS });
        }
        Ok(tokens)
    }

    /// The encoding of the empty prompt `""`, `[CLS] [SEP]`: the condition that
    /// classifier-free guidance drops to.
    pub fn unconditional(&self) -> Tokens {
        self.encode_any("").expect("the empty prompt tokenizes")
    }

    /// Tokenizes any text (a training caption) without the user-input checks,
    /// cutting it to [`MAX_TOKENS`]: the first 75 pieces, then `[SEP]` (CLIP's
    /// `truncate=True`). Empty text gives [`Self::unconditional`].
    pub fn encode_truncated(&self, text: &str) -> Result<Tokens, TextError> {
        let mut t = self.encode_any(text)?;
        if t.len() > MAX_TOKENS {
            t.ids.truncate(MAX_TOKENS - 1);
            t.tokens.truncate(MAX_TOKENS - 1);
            t.word_ids.truncate(MAX_TOKENS - 1);
            t.attention_mask.truncate(MAX_TOKENS);
            t.ids.push(self.sep);
            t.tokens.push("[SEP]".into());
            t.word_ids.push(None);
            let kept = t.word_ids.iter().flatten().max().map_or(0, |&w| w as usize + 1);
            t.words.truncate(kept);
        }
        Ok(t)
    }

    fn encode_any(&self, text: &str) -> Result<Tokens, TextError> {
        let enc = self.inner.encode(text, true).map_err(|e| TextError::Tokenizer(e.to_string()))?;
        let ids = enc.get_ids().to_vec();
        debug_assert!(ids.first() == Some(&self.cls) && ids.last() == Some(&self.sep));
        let word_ids = enc.get_word_ids().to_vec();
        // A word's text is the span from its first piece's start to its last piece's
        // end, in the original prompt (offsets are byte offsets into `text`).
        let n_words = word_ids.iter().flatten().max().map_or(0, |&w| w as usize + 1);
        let mut spans = vec![(usize::MAX, 0usize); n_words];
        for (w, &(a, b)) in word_ids.iter().zip(enc.get_offsets()) {
            if let Some(w) = *w {
                let s = &mut spans[w as usize];
                *s = (s.0.min(a), s.1.max(b));
            }
        }
        let words = spans.iter().map(|&(a, b)| text.get(a..b).unwrap_or("").to_string()).collect();
        Ok(Tokens {
            text: text.to_string(),
            attention_mask: vec![1; ids.len()],
            ids,
            tokens: enc.get_tokens().to_vec(),
            word_ids,
            words,
        })
    }
}
