//! Zero-shot editing through attention control: word swap, prompt
//! refinement, attention re-weighting and mirroring.

pub mod align;
pub mod controller;
#[cfg(test)]
mod official;

pub use align::align_tokens;
pub use controller::{CrossEdit, EditController, HeatMap, MirrorMode};
