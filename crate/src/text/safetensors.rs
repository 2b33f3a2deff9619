//! A minimal safetensors reader and writer, for what burn-store does not do:
//! checking a file before loading it (clear errors for truncated or corrupt
//! files), converting float32 to float16, and the caption feature cache.
//!
//! Layout (<https://github.com/huggingface/safetensors>): an 8-byte little-endian
//! header length `n`, `n` bytes of JSON `{name: {dtype, shape, data_offsets: [begin, end]},
//! "__metadata__": {string: string}}`, then the tensor bytes (offsets relative to it).

use std::collections::BTreeMap;

use serde_json::{json, Map, Value};

use super::TextError;

/// One tensor's entry in the header.
#[derive(Debug, Clone, PartialEq)]
pub struct TensorInfo {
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

/// Bytes per element of the dtypes this project meets.
pub fn dtype_size(dtype: &str) -> Option<usize> {
    Some(match dtype {
        "F64" | "I64" | "U64" => 8,
        "F32" | "I32" | "U32" => 4,
        "F16" | "BF16" | "I16" | "U16" => 2,
        "I8" | "U8" | "BOOL" => 1,
        _ => return None,
    })
}

impl<'a> SafeTensors<'a> {
    /// Parses and validates the header: every tensor's byte range must lie in
    /// the file and match its dtype and shape.
    pub fn parse(bytes: &'a [u8]) -> Result<Self, TextError> {
        if bytes.len() < 8 {
            return Err(bad(format!("not a safetensors file: {} bytes, shorter than its header length", bytes.len())));
        }
        let n = u64::from_le_bytes(bytes[..8].try_into().unwrap());
        if n > (bytes.len() - 8) as u64 {
            return Err(bad(format!(
                "safetensors file is truncated or corrupt: its header claims {n} bytes, the file has {}",
                bytes.len()
            )));
        }
        let n = n as usize;
        let header: Map<String, Value> = serde_json::from_slice(&bytes[8..8 + n])
            .map_err(|e| bad(format!("safetensors header is not valid JSON: {e}")))?;
        let data = &bytes[8 + n..];
        let mut tensors = BTreeMap::new();
        let mut metadata = BTreeMap::new();
        for (name, entry) in header {
            if name == "__metadata__" {
                for (k, v) in entry.as_object().ok_or_else(|| bad("safetensors __metadata__ is not an object"))? {
                    metadata.insert(k.clone(), v.as_str().unwrap_or_default().to_string());
                }
                continue;
            }
            let info = parse_entry(&name, &entry)?;
            if info.end > data.len() {
                return Err(bad(format!(
                    "safetensors file is truncated: tensor '{name}' ends at byte {} of a {}-byte data section",
                    info.end,
                    data.len()
                )));
            }
            tensors.insert(name, info);
        }
        Ok(SafeTensors { tensors, metadata, data })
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

fn parse_entry(name: &str, entry: &Value) -> Result<TensorInfo, TextError> {
    let field = |k: &str| entry.get(k).ok_or_else(|| bad(format!("tensor '{name}': header has no '{k}'")));
    let dtype = field("dtype")?.as_str().unwrap_or_default().to_string();
    let size = dtype_size(&dtype).ok_or_else(|| bad(format!("tensor '{name}': unsupported dtype '{dtype}'")))?;
    let nums =
        |v: &Value| -> Option<Vec<usize>> { v.as_array()?.iter().map(|x| x.as_u64().map(|x| x as usize)).collect() };
    let shape = nums(field("shape")?).ok_or_else(|| bad(format!("tensor '{name}': bad shape")))?;
    let offsets = nums(field("data_offsets")?).filter(|o| o.len() == 2 && o[0] <= o[1]);
    let offsets = offsets.ok_or_else(|| bad(format!("tensor '{name}': bad data_offsets")))?;
    let (begin, end) = (offsets[0], offsets[1]);
    let count = shape.iter().try_fold(1usize, |a, &d| a.checked_mul(d));
    if count.and_then(|c| c.checked_mul(size)) != Some(end - begin) {
        return Err(bad(format!("tensor '{name}': {dtype} {shape:?} does not fill its {} bytes", end - begin)));
    }
    Ok(TensorInfo { dtype, shape, begin, end })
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
        let bytes = write(&[TensorOut { name: "a".into(), dtype: "F32", shape: vec![3], data: a.into() }], &meta);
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
    }
}
