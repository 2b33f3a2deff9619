//! Evaluation of motions apart from any learned evaluator: physical
//! plausibility ([`physics`]: foot skating, floor penetration, jitter).
//! Reconstruction MPJPE lives with the VAE ([`crate::vae::eval`]).

pub mod physics;

pub use physics::{physics, PhysicsStats};
