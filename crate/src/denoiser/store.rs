//! Denoiser weights files (see [`crate::store`] for the layout).

use super::{Denoiser, DenoiserConfig, DenoiserError};
use burn::tensor::{DType, Device};

const MAGIC: &[u8; 8] = b"SALADDEN";
/// 2: parameters as safetensors (1 was burn's burnpack record).
const VERSION: u32 = 2;

/// A denoiser with the config it was built from.
impl Denoiser {
    pub fn to_bytes(&self, config: &DenoiserConfig) -> Result<Vec<u8>, DenoiserError> {
        self.to_bytes_as(config, DType::F32)
    }

    /// The weights file with the parameters stored as `dtype` (F32 or F16).
    pub fn to_bytes_as(&self, config: &DenoiserConfig, dtype: DType) -> Result<Vec<u8>, DenoiserError> {
        let params = crate::store::params_to_bytes(self, dtype).map_err(|e| DenoiserError::Weights(e.to_string()))?;
        crate::store::pack(MAGIC, VERSION, config, &params).map_err(|e| DenoiserError::Weights(e.to_string()))
    }

    pub fn load_bytes(bytes: &[u8], device: &Device) -> Result<(Self, DenoiserConfig), DenoiserError> {
        let (config, record): (DenoiserConfig, _) = crate::store::unpack(MAGIC, VERSION, bytes, "denoiser")
            .map_err(|e| DenoiserError::Weights(e.to_string()))?;
        let mut model = config.init(device)?;
        crate::store::params_from_bytes(&mut model, record, "denoiser")
            .map_err(|e| DenoiserError::Weights(e.to_string()))?;
        Ok((model, config))
    }
}
