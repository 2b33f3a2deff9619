//! Token features of training captions, encoded once and kept in one file, so
//! training never runs the text encoder.
//!
//! File format: a safetensors file (readable with Python's `safetensors`) with
//! - `features`: F16 or F32 `[T, 384]`, the token states of all captions one after another;
//! - `ids`: I32 `[T]`, their WordPiece ids;
//! - `offsets`: I64 `[N + 1]`, caption `i` owns rows `offsets[i]..offsets[i + 1]`;
//! - metadata `captions` (JSON array of the N caption texts, the keys), `weights_sha256`
//!   (the encoder weights it was made with), `kind` = `salad-text-features`, `version` = `1`.
//!
//! Captions longer than 77 tokens are cut as [`TextTokenizer::encode_truncated`] does.
//!
//! [`TextTokenizer::encode_truncated`]: super::TextTokenizer::encode_truncated

use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap};

use burn::tensor::{Bool, Device, Tensor, TensorData};
use half::f16;

use super::safetensors::{f32s, write, SafeTensors, TensorOut};
use super::{TextEncoder, TextError};

const KIND: &str = "salad-text-features";
const VERSION: &str = "1";

/// Element type of the stored features. F16 halves the file; its rounding
/// (relative 2⁻¹¹ ≈ 5e-4) is far below what the denoiser can tell apart.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CacheDType {
    F16,
    F32,
}

#[derive(Debug, Clone, PartialEq)]
enum Store {
    F16(Vec<f16>),
    F32(Vec<f32>),
}

/// Caption text → token features `[L, H]`.
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureCache {
    hidden: usize,
    weights_sha256: String,
    captions: Vec<String>,
    index: HashMap<String, usize>,
    offsets: Vec<usize>,
    ids: Vec<u32>,
    store: Store,
}

fn err(msg: impl Into<String>) -> TextError {
    TextError::Cache(msg.into())
}

impl FeatureCache {
    /// Encodes the distinct captions in batches of `batch_size` (similar lengths
    /// together, so little padding).
    pub fn build<S: AsRef<str>>(
        encoder: &TextEncoder,
        captions: &[S],
        dtype: CacheDType,
        batch_size: usize,
    ) -> Result<Self, TextError> {
        Self::build_with_progress(encoder, captions, dtype, batch_size, |_, _| {})
    }

    /// [`Self::build`], calling `progress(done, total)` after every batch.
    pub fn build_with_progress<S: AsRef<str>>(
        encoder: &TextEncoder,
        captions: &[S],
        dtype: CacheDType,
        batch_size: usize,
        mut progress: impl FnMut(usize, usize),
    ) -> Result<Self, TextError> {
        let mut distinct: Vec<String> = Vec::new();
        let mut index = HashMap::new();
        for c in captions {
            let c = c.as_ref();
            if !index.contains_key(c) {
                index.insert(c.to_string(), distinct.len());
                distinct.push(c.to_string());
            }
        }
        let tokens = distinct.iter().map(|c| encoder.tokenizer().encode_truncated(c)).collect::<Result<Vec<_>, _>>()?;
        let mut offsets = vec![0];
        for t in &tokens {
            offsets.push(offsets.last().unwrap() + t.len());
        }
        let h = encoder.hidden_size();
        let total = *offsets.last().unwrap();
        let mut features = vec![0f32; total * h];
        let ids: Vec<u32> = tokens.iter().flat_map(|t| t.ids.iter().copied()).collect();
        let mut order: Vec<usize> = (0..tokens.len()).collect();
        order.sort_by_key(|&i| tokens[i].len());
        let mut done = 0;
        for chunk in order.chunks(batch_size.max(1)) {
            let out = encoder.forward(chunk.iter().map(|&i| tokens[i].clone()).collect())?;
            let [_, l, _] = out.hidden.dims();
            let hidden: Vec<f32> =
                out.hidden.into_data().try_into_vec_as::<f32>().map_err(|e| err(format!("{e:?}")))?;
            for (row, &i) in chunk.iter().enumerate() {
                let n = tokens[i].len();
                let src = &hidden[row * l * h..(row * l + n) * h];
                features[offsets[i] * h..offsets[i + 1] * h].copy_from_slice(src);
            }
            done += chunk.len();
            progress(done, tokens.len());
        }
        let store = match dtype {
            CacheDType::F32 => Store::F32(features),
            CacheDType::F16 => Store::F16(features.iter().map(|&x| f16::from_f32(x)).collect()),
        };
        Ok(FeatureCache {
            hidden: h,
            weights_sha256: encoder.weights_sha256().to_string(),
            captions: distinct,
            index,
            offsets,
            ids,
            store,
        })
    }

    /// Number of distinct captions.
    pub fn len(&self) -> usize {
        self.captions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.captions.is_empty()
    }

    pub fn contains(&self, caption: &str) -> bool {
        self.index.contains_key(caption)
    }

    /// The captions, in the order first given.
    pub fn captions(&self) -> &[String] {
        &self.captions
    }

    pub fn dtype(&self) -> CacheDType {
        match self.store {
            Store::F16(_) => CacheDType::F16,
            Store::F32(_) => CacheDType::F32,
        }
    }

    pub fn hidden_size(&self) -> usize {
        self.hidden
    }

    /// SHA-256 of the encoder weights the features were made with.
    pub fn weights_sha256(&self) -> &str {
        &self.weights_sha256
    }

    /// Errors if `encoder` is not the one this cache was made with.
    pub fn check_encoder(&self, encoder: &TextEncoder) -> Result<(), TextError> {
        if encoder.weights_sha256() != self.weights_sha256 {
            return Err(err(format!(
                "made with encoder weights {}, not these ({}): rebuild the cache",
                self.weights_sha256,
                encoder.weights_sha256()
            )));
        }
        Ok(())
    }

    /// WordPiece ids of a caption (`[CLS]` … `[SEP]`).
    pub fn ids(&self, caption: &str) -> Option<&[u32]> {
        let i = *self.index.get(caption)?;
        Some(&self.ids[self.offsets[i]..self.offsets[i + 1]])
    }

    /// Token features of a caption, row-major `[L, H]` as f32.
    pub fn features(&self, caption: &str) -> Option<Vec<f32>> {
        let i = *self.index.get(caption)?;
        let (a, b) = (self.offsets[i] * self.hidden, self.offsets[i + 1] * self.hidden);
        Some(match &self.store {
            Store::F16(v) => v[a..b].iter().map(|x| x.to_f32()).collect(),
            Store::F32(v) => v[a..b].to_vec(),
        })
    }

    /// A padded training batch: features `[B, L, H]` (zeros past each caption's
    /// end) and mask `[B, L]`, L the longest caption of the batch.
    pub fn batch(&self, captions: &[&str], device: &Device) -> Result<(Tensor<3>, Tensor<2, Bool>), TextError> {
        let rows = captions
            .iter()
            .map(|c| self.features(c).ok_or_else(|| err(format!("caption not in the cache: {c:?}"))))
            .collect::<Result<Vec<_>, _>>()?;
        let (b, h) = (rows.len(), self.hidden);
        let l = rows.iter().map(|r| r.len() / h).max().unwrap_or(0);
        let mut data = vec![0f32; b * l * h];
        let mut mask = vec![false; b * l];
        for (i, r) in rows.iter().enumerate() {
            data[i * l * h..i * l * h + r.len()].copy_from_slice(r);
            mask[i * l..i * l + r.len() / h].iter_mut().for_each(|m| *m = true);
        }
        Ok((
            Tensor::from_data(TensorData::new(data, [b, l, h]), device),
            Tensor::from_data(TensorData::new(mask, [b, l]), device),
        ))
    }

    /// The cache file (see the module docs).
    pub fn to_bytes(&self) -> Vec<u8> {
        let t = *self.offsets.last().unwrap_or(&0);
        let (dtype, features): (&'static str, Vec<u8>) = match &self.store {
            Store::F16(v) => ("F16", v.iter().flat_map(|x| x.to_le_bytes()).collect()),
            Store::F32(v) => ("F32", v.iter().flat_map(|x| x.to_le_bytes()).collect()),
        };
        let ids: Vec<u8> = self.ids.iter().flat_map(|&x| (x as i32).to_le_bytes()).collect();
        let offsets: Vec<u8> = self.offsets.iter().flat_map(|&x| (x as i64).to_le_bytes()).collect();
        let tensors = [
            TensorOut { name: "features".into(), dtype, shape: vec![t, self.hidden], data: Cow::Owned(features) },
            TensorOut { name: "ids".into(), dtype: "I32", shape: vec![t], data: Cow::Owned(ids) },
            TensorOut {
                name: "offsets".into(),
                dtype: "I64",
                shape: vec![self.offsets.len()],
                data: Cow::Owned(offsets),
            },
        ];
        let meta = BTreeMap::from([
            ("kind".to_string(), KIND.to_string()),
            ("version".to_string(), VERSION.to_string()),
            ("weights_sha256".to_string(), self.weights_sha256.clone()),
            ("captions".to_string(), serde_json::to_string(&self.captions).expect("strings serialise")),
        ]);
        write(&tensors, &meta)
    }

    /// Reads [`Self::to_bytes`]'s output back, checking its consistency.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, TextError> {
        let st = SafeTensors::parse(bytes).map_err(|e| err(e.to_string().replace("text encoder weights: ", "")))?;
        if st.metadata.get("kind").map(String::as_str) != Some(KIND) {
            return Err(err("not a SALAD text feature cache"));
        }
        if st.metadata.get("version").map(String::as_str) != Some(VERSION) {
            return Err(err(format!("version {:?}, this build reads {VERSION}", st.metadata.get("version"))));
        }
        let captions: Vec<String> = serde_json::from_str(st.metadata.get("captions").map_or("", |s| s.as_str()))
            .map_err(|e| err(format!("bad caption list: {e}")))?;
        let get = |name: &str, dtype: &[&str]| -> Result<_, TextError> {
            let info = st.tensors.get(name).ok_or_else(|| err(format!("no '{name}' tensor")))?;
            if !dtype.contains(&info.dtype.as_str()) {
                return Err(err(format!("'{name}' is {}", info.dtype)));
            }
            Ok((info.clone(), st.bytes(name).unwrap()))
        };
        let (finfo, fbytes) = get("features", &["F16", "F32"])?;
        let (_, ibytes) = get("ids", &["I32"])?;
        let (_, obytes) = get("offsets", &["I64"])?;
        let [t, hidden] = finfo.shape[..] else { return Err(err("'features' is not 2-D")) };
        let offsets: Vec<usize> =
            obytes.chunks_exact(8).map(|c| i64::from_le_bytes(c.try_into().unwrap()) as usize).collect();
        let ids: Vec<u32> = ibytes.chunks_exact(4).map(|c| i32::from_le_bytes(c.try_into().unwrap()) as u32).collect();
        let monotone = offsets.first() == Some(&0) && offsets.windows(2).all(|w| w[0] < w[1]);
        if offsets.len() != captions.len() + 1 || !monotone || offsets.last() != Some(&t) || ids.len() != t {
            return Err(err("offsets, ids, features and captions disagree (corrupt file)"));
        }
        let store = match finfo.dtype.as_str() {
            "F16" => Store::F16(fbytes.chunks_exact(2).map(|c| f16::from_le_bytes([c[0], c[1]])).collect()),
            _ => Store::F32(f32s(fbytes)),
        };
        let index: HashMap<String, usize> = captions.iter().enumerate().map(|(i, c)| (c.clone(), i)).collect();
        if index.len() != captions.len() {
            return Err(err("duplicate captions (corrupt file)"));
        }
        let weights_sha256 = st.metadata.get("weights_sha256").cloned().unwrap_or_default();
        Ok(FeatureCache { hidden, weights_sha256, captions, index, offsets, ids, store })
    }

    #[cfg(not(target_arch = "wasm32"))]
    pub fn save(&self, path: &std::path::Path) -> Result<(), TextError> {
        super::write_atomic(path, &self.to_bytes())
    }

    #[cfg(not(target_arch = "wasm32"))]
    pub fn load(path: &std::path::Path) -> Result<Self, TextError> {
        let bytes = std::fs::read(path).map_err(|e| TextError::Io(format!("{}: {e}", path.display())))?;
        Self::from_bytes(&bytes).map_err(|e| err(format!("{}: {e}", path.display())))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two captions of 2 and 3 tokens, hidden size 2, made by hand.
    fn sample(dtype: CacheDType) -> FeatureCache {
        let captions = vec!["a".to_string(), "b c".to_string()];
        let index = captions.iter().enumerate().map(|(i, c)| (c.clone(), i)).collect();
        let f: Vec<f32> = (0..10).map(|x| x as f32 * 0.25 - 1.0).collect();
        let store = match dtype {
            CacheDType::F16 => Store::F16(f.iter().map(|&x| f16::from_f32(x)).collect()),
            CacheDType::F32 => Store::F32(f),
        };
        let ids = vec![101, 102, 101, 1038, 102];
        FeatureCache { hidden: 2, weights_sha256: "abc".into(), captions, index, offsets: vec![0, 2, 5], ids, store }
    }

    #[test]
    fn round_trip_both_dtypes() {
        for dtype in [CacheDType::F16, CacheDType::F32] {
            let c = sample(dtype);
            let back = FeatureCache::from_bytes(&c.to_bytes()).unwrap();
            assert_eq!(back, c);
            assert_eq!(back.features("b c").unwrap(), vec![0.0, 0.25, 0.5, 0.75, 1.0, 1.25]);
            assert_eq!(back.features("nope"), None);
        }
    }

    #[test]
    fn batch_pads_and_masks() {
        let c = sample(CacheDType::F32);
        let (x, m) = c.batch(&["a", "b c"], &Device::flex()).unwrap();
        assert_eq!(x.dims(), [2, 3, 2]);
        let m: Vec<bool> = m.into_data().try_into_vec_as().unwrap();
        assert_eq!(m, vec![true, true, false, true, true, true]);
        let x: Vec<f32> = x.into_data().try_into_vec_as().unwrap();
        assert_eq!(&x[..6], &[-1.0, -0.75, -0.5, -0.25, 0.0, 0.0]);
        assert!(c.batch(&["missing"], &Device::flex()).unwrap_err().to_string().contains("not in the cache"));
    }

    #[test]
    fn corrupt_files_are_errors() {
        let bytes = sample(CacheDType::F16).to_bytes();
        let msg = |b: &[u8]| FeatureCache::from_bytes(b).unwrap_err().to_string();
        assert!(msg(&bytes[..bytes.len() - 3]).contains("truncated"), "{}", msg(&bytes[..bytes.len() - 3]));
        assert!(msg(b"nonsense").contains("truncated") || msg(b"nonsense").contains("not a"));
        let other = write(&[], &BTreeMap::new());
        assert!(msg(&other).contains("not a SALAD text feature cache"));
    }
}
