//! Denoiser weights files (see [`crate::store`] for the layout).

use super::{Denoiser, DenoiserConfig, DenoiserError};
use burn::tensor::{DType, Device};

/// 3: plain safetensors (2 was the earlier container, still read; 1 burn's burnpack record).
pub(crate) const KIND: crate::store::Kind = crate::store::Kind {
    name: "denoiser",
    title: "denoiser",
    version: 3,
    legacy_magic: b"SALADDEN",
    legacy_version: 2,
};

/// A denoiser with the config it was built from.
impl Denoiser {
    pub fn to_bytes(&self, config: &DenoiserConfig) -> Result<Vec<u8>, DenoiserError> {
        self.to_bytes_as(config, DType::F32)
    }

    /// The weights file with the parameters stored as `dtype` (F32 or F16).
    pub fn to_bytes_as(&self, config: &DenoiserConfig, dtype: DType) -> Result<Vec<u8>, DenoiserError> {
        crate::store::save(self, &KIND, config, dtype).map_err(|e| DenoiserError::Weights(e.to_string()))
    }

    pub fn load_bytes(bytes: &[u8], device: &Device) -> Result<(Self, DenoiserConfig), DenoiserError> {
        let (config, record): (DenoiserConfig, _) =
            crate::store::open(&KIND, bytes).map_err(|e| DenoiserError::Weights(e.to_string()))?;
        let mut model = config.init(device)?;
        crate::store::params_from_bytes(&mut model, record, KIND.title)
            .map_err(|e| DenoiserError::Weights(e.to_string()))?;
        Ok((model, config))
    }
}
