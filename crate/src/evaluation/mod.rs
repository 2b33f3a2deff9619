//! Evaluation of generated motion: physical plausibility ([`physics`]: foot
//! skating, floor penetration, jitter) and the project's own learned
//! evaluator ([`encoders`], trained by [`train`]) behind the text-to-motion
//! [`metrics`]. Reconstruction MPJPE lives with the VAE ([`crate::vae::eval`]).

pub mod edits;
pub mod encoders;
pub mod families;
#[cfg(not(target_arch = "wasm32"))]
pub mod metrics;
pub mod physics;
#[cfg(not(target_arch = "wasm32"))]
pub mod train;

pub use encoders::{Evaluator, EvaluatorConfig};
pub use physics::{physics, PhysicsStats};
