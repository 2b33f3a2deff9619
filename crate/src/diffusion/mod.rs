//! The diffusion process apart from the network, as diffusers does it: the
//! noise schedule with v-prediction algebra, and the DDIM sampler.

pub mod ddim;
pub mod schedule;

pub use ddim::Ddim;
pub use schedule::NoiseSchedule;
