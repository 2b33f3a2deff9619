//! Safetensors files through the `safetensors` crate: parsing with errors
//! that say what is wrong (truncated, corrupt, not safetensors at all), and a
//! writer with a reproducible header for the text encoder's float16 file and
//! the caption feature cache.
//!
//! Layout (<https://github.com/huggingface/safetensors>): an 8-byte little-endian
//! header length `n`, `n` bytes of JSON `{name: {dtype, shape, data_offsets: [begin, end]},
//! "__metadata__": {string: string}}`, then the tensor bytes (offsets relative to it).

use std::collections::BTreeMap;

use safetensors::SafeTensorError;
use serde_json::{json, Map, Value};

use super::TextError;

/// One tensor's entry in the header.
#[derive(Debug, Clone, PartialEq)]
pub struct TensorInfo {
    /// The dtype's safetensors name: "F32", "F16", "I32", ...
    pub dtype: String,
    pub shape: Vec<usize>,
    /// Byte range inside the data section.
    pub begin: usize,
    pub end: usize,
}

/// A parsed safetensors file: its header, checked against the file's length.
#[derive(Debug)]
pub struct SafeTensors<'a> {
    pub tensors: BTreeMap<String, TensorInfo>,
    pub metadata: BTreeMap<String, String>,
    pub data: &'a [u8],
}

fn bad(msg: impl Into<String>) -> TextError {
    TextError::Weights(msg.into())
}

/// The crate's error in this project's words, with the file's size.
fn describe(e: SafeTensorError, bytes: &[u8]) -> TextError {
    let claimed = bytes.get(..8).map(|b| u64::from_le_bytes(b.try_into().unwrap()));
    bad(match e {
        SafeTensorError::HeaderTooSmall => {
            format!("not a safetensors file: {} bytes, shorter than its header length", bytes.len())
        }
        SafeTensorError::InvalidHeaderLength | SafeTensorError::HeaderTooLarge => format!(
            "safetensors file is truncated or corrupt: its header claims {} bytes, the file has {}",
            claimed.unwrap_or(0),
            bytes.len()
        ),
        SafeTensorError::InvalidHeader(e) => format!("safetensors header is not valid JSON (UTF-8: {e})"),
        SafeTensorError::InvalidHeaderDeserialization(e) | SafeTensorError::JsonError(e) => {
            format!("safetensors header is not valid JSON: {e}")
        }
        SafeTensorError::MetadataIncompleteBuffer => format!(
            "safetensors file is truncated or has trailing bytes: its tensors do not end where the file's {} bytes do",
            bytes.len()
        ),
        SafeTensorError::InvalidOffset(name) => format!("tensor '{name}': bad data_offsets"),
        other => format!("safetensors file is corrupt: {other}"),
    })
}

impl<'a> SafeTensors<'a> {
    /// Parses and validates the header: every tensor's byte range must lie in
    /// the file and match its dtype and shape.
    pub fn parse(bytes: &'a [u8]) -> Result<Self, TextError> {
        let (n, header) = safetensors::SafeTensors::read_metadata(bytes).map_err(|e| describe(e, bytes))?;
        let tensors = header
            .tensors()
            .into_iter()
            .map(|(name, t)| {
                let (begin, end) = t.data_offsets;
                (name, TensorInfo { dtype: t.dtype.to_string(), shape: t.shape.clone(), begin, end })
            })
            .collect();
        let metadata = header.metadata().clone().unwrap_or_default().into_iter().collect();
        Ok(SafeTensors { tensors, metadata, data: &bytes[8 + n..] })
    }

    /// The raw bytes of a tensor.
    pub fn bytes(&self, name: &str) -> Option<&'a [u8]> {
        self.tensors.get(name).map(|t| &self.data[t.begin..t.end])
    }

    /// A tensor's info, or an error naming it.
    pub fn info(&self, name: &str) -> Result<&TensorInfo, TextError> {
        self.tensors.get(name).ok_or_else(|| bad(format!("tensor '{name}' is missing")))
    }
}

/// A tensor to write: name, dtype, shape, little-endian bytes.
pub struct TensorOut<'a> {
    pub name: String,
    pub dtype: &'static str,
    pub shape: Vec<usize>,
    pub data: std::borrow::Cow<'a, [u8]>,
}

/// Serialises tensors (in the given order) and string metadata. The header is
/// padded with spaces to a multiple of 8 bytes so the data stays aligned.
/// Written here rather than by `safetensors::serialize`, whose metadata is a
/// `HashMap`: its entries come out in a random order, and the same tensors
/// must give the same bytes (the manifests hold their SHA-256).
pub fn write(tensors: &[TensorOut<'_>], metadata: &BTreeMap<String, String>) -> Vec<u8> {
    let mut header = Map::new();
    if !metadata.is_empty() {
        header.insert("__metadata__".into(), json!(metadata));
    }
    let mut offset = 0;
    for t in tensors {
        let end = offset + t.data.len();
        header.insert(t.name.clone(), json!({"dtype": t.dtype, "shape": t.shape, "data_offsets": [offset, end]}));
        offset = end;
    }
    let mut json = serde_json::to_vec(&Value::Object(header)).expect("a JSON map serialises");
    while !(8 + json.len()).is_multiple_of(8) {
        json.push(b' ');
    }
    let mut out = Vec::with_capacity(8 + json.len() + offset);
    out.extend_from_slice(&(json.len() as u64).to_le_bytes());
    out.extend_from_slice(&json);
    for t in tensors {
        out.extend_from_slice(&t.data);
    }
    out
}

/// Little-endian f32s from bytes (length must be a multiple of 4).
pub fn f32s(bytes: &[u8]) -> Vec<f32> {
    bytes.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn write_then_parse_round_trips() {
        let a: Vec<u8> = [1.0f32, 2.0, 3.0].iter().flat_map(|x| x.to_le_bytes()).collect();
        let meta = BTreeMap::from([("k".to_string(), "v".to_string())]);
        let bytes =
            write(&[TensorOut { name: "a".into(), dtype: "F32", shape: vec![3], data: a.clone().into() }], &meta);
        let st = SafeTensors::parse(&bytes).unwrap();
        assert_eq!(st.metadata["k"], "v");
        assert_eq!(f32s(st.bytes("a").unwrap()), vec![1.0, 2.0, 3.0]);
        assert_eq!((bytes.len() - 12) % 8, 0, "data section is aligned");
        // Truncated and corrupt files are errors that say so.
        let e = SafeTensors::parse(&bytes[..bytes.len() - 1]).unwrap_err().to_string();
        assert!(e.contains("truncated"), "{e}");
        assert!(SafeTensors::parse(&bytes[..20]).unwrap_err().to_string().contains("truncated"));
        assert!(SafeTensors::parse(b"abc").unwrap_err().to_string().contains("not a safetensors"));
        let mut garbled = bytes.clone();
        garbled[8] = b'#';
        assert!(SafeTensors::parse(&garbled).unwrap_err().to_string().contains("JSON"));
        // A shape that does not fill the tensor's bytes, and trailing bytes.
        let wrong =
            write(&[TensorOut { name: "a".into(), dtype: "F32", shape: vec![2], data: a.clone().into() }], &meta);
        let e = SafeTensors::parse(&wrong).unwrap_err().to_string();
        assert!(e.contains("corrupt"), "{e}");
        let mut longer = bytes.clone();
        longer.push(0);
        assert!(SafeTensors::parse(&longer).unwrap_err().to_string().contains("trailing"));
    }
}
