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

pub use features::{process_file, recover_from_ric, Features, Layout, FEET_THRESHOLD};
pub use foot_lock::lock_feet;
pub use kinematics::Pose;
