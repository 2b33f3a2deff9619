//! `.npy` reading and writing of float32 arrays (through `npyz`).

use std::io::{Read, Write};
use std::path::Path;

/// What was wrong with a `.npy` file or its bytes.
#[derive(Debug, thiserror::Error)]
pub enum NpyError {
    #[error("not a .npy file: {0}")]
    Header(std::io::Error),
    #[error("Fortran-ordered arrays are not supported")]
    FortranOrder,
    #[error("unsupported dtype {0}; expected float32 or float64")]
    Dtype(String),
    #[error("bad {dtype} data: {source}")]
    Data { dtype: &'static str, source: std::io::Error },
    #[error("truncated: shape {shape:?} needs {expected} values, found {found}")]
    Truncated { shape: Vec<usize>, expected: usize, found: usize },
    #[error("{}: {source}", path.display())]
    Io { path: std::path::PathBuf, source: std::io::Error },
    #[error("{}: {source}", path.display())]
    File { path: std::path::PathBuf, source: Box<NpyError> },
}

/// An n-dimensional float32 array in C order.
#[derive(Debug, Clone, PartialEq)]
pub struct Array {
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

/// Parse `.npy` bytes holding float32 or float64 values (C order).
pub fn read_bytes(bytes: &[u8]) -> Result<Array, NpyError> {
    let npy = npyz::NpyFile::new(bytes).map_err(NpyError::Header)?;
    if npy.order() != npyz::Order::C {
        return Err(NpyError::FortranOrder);
    }
    let shape: Vec<usize> = npy.shape().iter().map(|&s| s as usize).collect();
    let expected: usize = shape.iter().product();
    let descr = npy.dtype().descr();
    let data: Vec<f32> = if descr.contains("f4") {
        npy.into_vec::<f32>().map_err(|source| NpyError::Data { dtype: "float32", source })?
    } else if descr.contains("f8") {
        let v = npy.into_vec::<f64>().map_err(|source| NpyError::Data { dtype: "float64", source })?;
        v.into_iter().map(|v| v as f32).collect()
    } else {
        return Err(NpyError::Dtype(descr));
    };
    if data.len() != expected {
        return Err(NpyError::Truncated { shape, expected, found: data.len() });
    }
    Ok(Array { shape, data })
}

pub fn read(path: &Path) -> Result<Array, NpyError> {
    let mut bytes = Vec::new();
    std::fs::File::open(path)
        .and_then(|mut f| f.read_to_end(&mut bytes))
        .map_err(|source| NpyError::Io { path: path.to_path_buf(), source })?;
    read_bytes(&bytes).map_err(|e| NpyError::File { path: path.to_path_buf(), source: Box::new(e) })
}

/// Serialise a float32 array as `.npy` bytes.
pub fn to_bytes(shape: &[usize], data: &[f32]) -> Vec<u8> {
    let mut out = Vec::new();
    let shape64: Vec<u64> = shape.iter().map(|&s| s as u64).collect();
    use npyz::WriterBuilder;
    let mut w = npyz::WriteOptions::<f32>::new()
        .default_dtype()
        .shape(&shape64)
        .writer(&mut out)
        .begin_nd()
        .expect("writing to memory");
    w.extend(data.iter().copied()).expect("writing to memory");
    w.finish().expect("writing to memory");
    out
}

pub fn write(path: &Path, shape: &[usize], data: &[f32]) -> Result<(), NpyError> {
    let bytes = to_bytes(shape, data);
    std::fs::File::create(path)
        .and_then(|mut f| f.write_all(&bytes))
        .map_err(|source| NpyError::Io { path: path.to_path_buf(), source })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_errors() {
        let bytes = to_bytes(&[2, 3], &[1.0, 2.0, 3.0, 4.0, 5.0, 6.5]);
        let a = read_bytes(&bytes).unwrap();
        assert_eq!(a.shape, vec![2, 3]);
        assert_eq!(a.data[5], 6.5);
        assert!(read_bytes(b"hello").is_err());
        assert!(read_bytes(&bytes[..bytes.len() - 4]).is_err());
    }
}
