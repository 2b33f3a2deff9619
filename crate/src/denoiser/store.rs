//! Denoiser weights files (see [`crate::store`] for the layout).

use super::{Denoiser, DenoiserConfig};
use burn::module::Module;
use burn::store::ModuleRecord;
use burn::tensor::{Bytes, Device};

const MAGIC: &[u8; 8] = b"SALADDEN";
const VERSION: u32 = 1;

/// A denoiser with the config it was built from.
impl Denoiser {
    pub fn to_bytes(&self, config: &DenoiserConfig) -> Result<Vec<u8>, String> {
        let record = self.clone().into_record().into_bytes().map_err(|e| e.to_string())?;
        crate::store::pack(MAGIC, VERSION, config, &record)
    }

    pub fn load_bytes(bytes: &[u8], device: &Device) -> Result<(Self, DenoiserConfig), String> {
        let (config, record): (DenoiserConfig, _) = crate::store::unpack(MAGIC, VERSION, bytes, "denoiser")?;
        let model = config.init(device)?;
        let record = ModuleRecord::from_bytes(Bytes::from_bytes_vec(record.to_vec()))
            .map_err(|e| format!("the denoiser's parameter record is corrupt: {e}"))?;
        let model = model.try_load_record(record).map_err(|e| format!("the weights do not fit this denoiser: {e}"))?;
        Ok((model, config))
    }
}
