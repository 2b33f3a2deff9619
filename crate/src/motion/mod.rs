//! Motion representation: quaternion math, HumanML3D kinematics, the
//! 263-dimensional features, and SALAD's joint-wise split of them.

pub mod features;
pub mod foot_lock;
pub mod foot_plant;
pub mod joint_split;
pub mod kinematics;
pub mod mirror;
pub mod normalize;
pub mod quat;
pub mod smooth;

pub use features::{process_file, recover_from_ric, Features, Layout, FEET_THRESHOLD};
pub use foot_lock::lock_feet;
pub use kinematics::Pose;

/// Joint positions or statistics that features cannot be computed from.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MotionError {
    #[error("a clip needs at least 2 frames, got {0}")]
    TooShort(usize),
    #[error("every frame needs {0} joints")]
    JointCount(usize),
    #[error("joint positions contain NaN or infinity")]
    NotFinite,
    #[error("features contain NaN (degenerate pose: zero-length bone or collinear hips)")]
    Degenerate,
    #[error("Mean has {mean} values but Std has {std}")]
    StatsLength { mean: usize, std: usize },
    #[error("Std[{index}] = {value} is not a positive number")]
    Std { index: usize, value: f32 },
    #[error("Mean contains NaN or infinity")]
    Mean,
    #[error("no clips to compute Mean/Std from")]
    NoClips,
}
