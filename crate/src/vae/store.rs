//! Weights files: the architecture and the parameters in one blob, so a
//! file alone rebuilds the VAE, natively and in the browser.
//!
//! Layout: [`crate::store`]: safetensors with kind `vae` and the JSON
//! [`VaeConfig`] in its metadata, the parameters float32, or float16 for
//! shipping (loaded as float32 either way).

use burn::tensor::{DType, Device};

use super::{Vae, VaeConfig, VaeError};

const KIND: crate::store::Kind =
    crate::store::Kind { name: "vae", title: "VAE", version: 3, legacy_magic: b"SALADVAE", legacy_version: 2 };

impl Vae {
    /// The weights file as bytes (see the module docs for the layout).
    pub fn to_bytes(&self) -> Result<Vec<u8>, VaeError> {
        self.to_bytes_as(DType::F32)
    }

    /// The weights file with the parameters stored as `dtype` (F32 or F16).
    pub fn to_bytes_as(&self, dtype: DType) -> Result<Vec<u8>, VaeError> {
        crate::store::save(self, &KIND, &self.config, dtype).map_err(|e| VaeError::Format(e.to_string()))
    }

    /// Rebuilds a VAE from [`Vae::to_bytes`]'s output, on `device`.
    pub fn load_bytes(bytes: &[u8], device: &Device) -> Result<Self, VaeError> {
        let (config, record) = split(bytes)?;
        let mut vae = Vae::new(&config, device)?;
        crate::store::params_from_bytes(&mut vae, record, KIND.title).map_err(|e| VaeError::Format(e.to_string()))?;
        Ok(vae)
    }

    /// Writes the weights file atomically (a temporary file, then a rename).
    #[cfg(not(target_arch = "wasm32"))]
    pub fn save_weights(&self, path: &std::path::Path) -> Result<(), VaeError> {
        let io = |e: std::io::Error| VaeError::Format(format!("{}: {e}", path.display()));
        let tmp = path.with_extension("tmp");
        std::fs::write(&tmp, self.to_bytes()?).map_err(io)?;
        std::fs::rename(&tmp, path).map_err(io)
    }

    #[cfg(not(target_arch = "wasm32"))]
    pub fn load_weights(path: &std::path::Path, device: &Device) -> Result<Self, VaeError> {
        let bytes = std::fs::read(path).map_err(|e| VaeError::Format(format!("{}: {e}", path.display())))?;
        Self::load_bytes(&bytes, device).map_err(|e| VaeError::Format(format!("{}: {e}", path.display())))
    }
}

/// Splits a weights file into its config and its parameter record.
fn split(bytes: &[u8]) -> Result<(VaeConfig, &[u8]), VaeError> {
    crate::store::open(&KIND, bytes).map_err(|e| VaeError::Format(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vae::tests::{device, to_vec};
    use burn::tensor::{Distribution, Tensor};

    fn roundtrip_on(dev: Device) {
        let vae = Vae::new(&VaeConfig::paper(), &dev).unwrap();
        let z = Tensor::<4>::random([2, 5, 7, 32], Distribution::Normal(0.0, 1.0), &dev);
        let before = to_vec(vae.decode(z.clone()).unwrap());
        let bytes = vae.to_bytes().unwrap();
        let loaded = Vae::load_bytes(&bytes, &dev).unwrap();
        assert_eq!(loaded.config, vae.config);
        let after = to_vec(loaded.decode(z).unwrap());
        // Bit for bit.
        assert!(before.iter().zip(&after).all(|(a, b)| a.to_bits() == b.to_bits()));
        // And the file itself: the same weights, the same bytes (checksums in
        // bundles, reproducible training runs).
        for dtype in [DType::F32, DType::F16] {
            let first = vae.to_bytes_as(dtype).unwrap();
            assert!((0..4).all(|_| loaded.to_bytes_as(dtype).unwrap() == first), "{dtype:?} files differ");
        }
    }

    #[test]
    fn save_load_decode_is_bit_exact_on_flex() {
        roundtrip_on(Device::flex());
    }

    #[test]
    #[allow(deprecated)]
    fn save_load_decode_is_bit_exact_on_ndarray() {
        roundtrip_on(Device::ndarray());
    }

    #[test]
    fn half_precision_file_is_half_the_size_and_decodes_closely() {
        let dev = device();
        let vae = Vae::new(&VaeConfig::paper(), &dev).unwrap();
        let (full, half) = (vae.to_bytes().unwrap(), vae.to_bytes_as(DType::F16).unwrap());
        assert!((half.len() as f64) < 0.56 * full.len() as f64, "{} vs {}", half.len(), full.len());
        let z = Tensor::<4>::random([1, 5, 7, 32], Distribution::Normal(0.0, 1.0), &dev);
        let a = to_vec(vae.decode(z.clone()).unwrap());
        let b = to_vec(Vae::load_bytes(&half, &dev).unwrap().decode(z).unwrap());
        let worst = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
        let scale = a.iter().map(|x| x.abs()).fold(0.0f32, f32::max);
        assert!(worst > 0.0 && worst < 5e-3 * scale.max(1.0), "f16 error {worst} (scale {scale})");
    }

    #[test]
    fn corrupt_and_mismatched_files_are_errors() {
        let dev = device();
        let vae = Vae::new(&VaeConfig::paper(), &dev).unwrap();
        let bytes = vae.to_bytes().unwrap();
        let msg = |b: &[u8]| Vae::load_bytes(b, &dev).unwrap_err().to_string();
        assert!(msg(b"hello").contains("not VAE weights"), "{}", msg(b"hello"));
        assert!(msg(&bytes[..20]).contains("not VAE weights"), "{}", msg(&bytes[..20]));
        let half = msg(&bytes[..bytes.len() / 2]);
        assert!(half.contains("corrupt") || half.contains("not safetensors"), "{half}");
        let other = |kind: &crate::store::Kind, c: &VaeConfig| crate::store::save(&vae, kind, c, DType::F32).unwrap();
        let v9 = crate::store::Kind { version: 9, ..KIND };
        assert!(msg(&other(&v9, &vae.config)).contains("version 9"));
        let den = crate::store::Kind { name: "denoiser", ..KIND };
        assert!(msg(&other(&den, &vae.config)).contains("holds a denoiser"));
        // A file whose config says 16 channels but whose parameters hold 32.
        let franken = other(&KIND, &VaeConfig { latent_dim: 16, ..VaeConfig::paper() });
        assert!(msg(&franken).contains("do not fit"), "{}", msg(&franken));
        // Any safetensors reader opens it: the config is in the metadata.
        let (_, meta) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
        let m = meta.metadata().clone().unwrap();
        assert_eq!((m["format"].as_str(), m["kind"].as_str()), ("salad-web", "vae"));
        assert_eq!(serde_json::from_str::<VaeConfig>(&m["config"]).unwrap(), vae.config);
        // A file of the earlier container still loads.
        let legacy = crate::store::pack_legacy(&KIND, &vae.config, &bytes);
        assert!(legacy.starts_with(b"SALADVAE"));
        let z = Tensor::<4>::random([1, 3, 7, 32], Distribution::Normal(0.0, 1.0), &dev);
        let (a, b) = (vae.decode(z.clone()).unwrap(), Vae::load_bytes(&legacy, &dev).unwrap().decode(z).unwrap());
        assert_eq!(to_vec(a), to_vec(b));
    }
}
