//! SALAD — skeleton-aware latent diffusion for text-driven motion generation
//! and editing (Hong et al., CVPR 2025), in Rust for native use and the browser.
//!
//! The folders follow the paper's parts: the skeleton and the motion
//! representation, BVH input and output, the dataset pipeline, and rendering.

#[cfg(feature = "train")]
pub mod backprop;
pub mod bvh;
pub mod data;
pub mod denoiser;
pub mod diffusion;
pub mod editing;
pub mod evaluation;
pub mod motion;
pub mod nn;
pub mod pipeline;
pub mod render;
pub mod skeleton;
pub mod store;
pub mod text;
#[cfg(feature = "train")]
pub mod training;
pub mod vae;
#[cfg(target_arch = "wasm32")]
pub mod wasm;

pub use motion::{Features, Pose};
pub use skeleton::{Skeleton, HUMANML3D};
