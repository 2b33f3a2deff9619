//! Datasets: `.npy` files, the HumanML3D folder format, the converters from
//! the shared motion capture, captions, and the dataset builder.

pub mod amc;
pub mod balance;
pub mod builder;
pub mod captions;
pub mod convert;
pub mod loader;
pub mod npy;
pub mod retarget;
pub mod sources;
