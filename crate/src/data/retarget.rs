//! Mapping source skeletons onto the 22 HumanML3D joints.
//!
//! Each rig is a table: for every HumanML3D joint, the source nodes whose
//! weighted average is its position. Joints a rig lacks (a third spine joint,
//! collar joints on the ASF rig) are synthesised as points between source
//! joints. Only the directions of these bones matter downstream: the
//! feature extraction retargets every bone to HumanML3D's reference lengths.

use crate::bvh::BvhMotion;
use crate::motion::quat::*;
use crate::motion::Pose;

/// A source rig: how to recognise it, its unit, and the joint table.
#[derive(Debug)]
pub struct Rig {
    pub name: &'static str,
    /// Metres per file unit.
    pub metres_per_unit: f64,
    /// Seconds to drop at the start (a calibration pose that blends into the motion).
    pub trim_start: f64,
    /// Sources of the 22 HumanML3D joints, in HumanML3D order.
    pub joints: [&'static [(&'static str, f64)]; 22],
}

impl Rig {
    fn matches(&self, m: &BvhMotion) -> bool {
        self.joints.iter().flat_map(|s| s.iter()).all(|(n, _)| m.node(n).is_some())
    }

    /// HumanML3D joint positions (metres) of every frame.
    pub fn map(&self, m: &BvhMotion) -> Result<Vec<Pose>, RigError> {
        let idx: Vec<Vec<(usize, f64)>> = self
            .joints
            .iter()
            .map(|src| {
                src.iter()
                    .map(|(n, w)| {
                        m.node(n)
                            .map(|i| (i, *w))
                            .ok_or_else(|| RigError::MissingJoint { rig: self.name, joint: n.to_string() })
                    })
                    .collect()
            })
            .collect::<Result<_, _>>()?;
        let skip = (self.trim_start / m.frame_time).round() as usize;
        Ok(m.positions
            .iter()
            .skip(skip)
            .map(|p| {
                idx.iter()
                    .map(|src| {
                        src.iter().fold([0.0; 3], |acc, &(i, w)| add(acc, scale(p[i], w * self.metres_per_unit)))
                    })
                    .collect()
            })
            .collect())
    }
}

/// Bandai Namco Research Motion Dataset: `joint_Root` (a floor projection,
/// unused) plus 21 joints, centimetres, `_L` = the performer's left. Its
/// spine has Spine and Chest; HumanML3D's spine3 (where the collars meet) is
/// placed between the two shoulder joints, which sit high on the chest.
pub const BANDAI: Rig = Rig {
    name: "bandai-namco",
    metres_per_unit: 0.01,
    trim_start: 0.0,
    joints: [
        &[("Hips", 1.0)],
        &[("UpperLeg_L", 1.0)],
        &[("UpperLeg_R", 1.0)],
        &[("Spine", 1.0)],
        &[("LowerLeg_L", 1.0)],
        &[("LowerLeg_R", 1.0)],
        &[("Chest", 1.0)],
        &[("Foot_L", 1.0)],
        &[("Foot_R", 1.0)],
        &[("Shoulder_L", 0.5), ("Shoulder_R", 0.5)],
        &[("Toes_L", 1.0)],
        &[("Toes_R", 1.0)],
        &[("Neck", 1.0)],
        &[("Shoulder_L", 1.0)],
        &[("Shoulder_R", 1.0)],
        &[("Head", 1.0)],
        &[("UpperArm_L", 1.0)],
        &[("UpperArm_R", 1.0)],
        &[("LowerArm_L", 1.0)],
        &[("LowerArm_R", 1.0)],
        &[("Hand_L", 1.0)],
        &[("Hand_R", 1.0)],
    ],
};

/// CMU takes converted to a 43-joint MotionBuilder-style rig (centimetres).
/// It has no toe joint: the foot's end site is the toe. The first frames are
/// a T-pose blending into the motion, so 0.1 s is trimmed.
pub const CMU_MB: Rig = Rig {
    name: "cmu-motionbuilder",
    metres_per_unit: 0.01,
    trim_start: 0.1,
    joints: [
        &[("hip", 1.0)],
        &[("lThigh", 1.0)],
        &[("rThigh", 1.0)],
        &[("abdomen", 1.0)],
        &[("lShin", 1.0)],
        &[("rShin", 1.0)],
        &[("chest", 1.0)],
        &[("lFoot", 1.0)],
        &[("rFoot", 1.0)],
        &[("lCollar", 0.5), ("rCollar", 0.5)],
        &[("lFoot/End", 1.0)],
        &[("rFoot/End", 1.0)],
        &[("neck", 1.0)],
        &[("lCollar", 1.0)],
        &[("rCollar", 1.0)],
        &[("head", 1.0)],
        &[("lShldr", 1.0)],
        &[("rShldr", 1.0)],
        &[("lForeArm", 1.0)],
        &[("rForeArm", 1.0)],
        &[("lHand", 1.0)],
        &[("rHand", 1.0)],
    ],
};

/// The 31-joint ASF skeleton of the CMU database, in CMU units
/// (× 0.056444 = metres). Clavicles start at the thorax, so HumanML3D's
/// collar joints are placed halfway along them; the neck base halfway up
/// the neck; spine2 halfway between upper back and thorax.
macro_rules! asf_rig {
    ($name:expr, $unit:expr, $hip:expr, $lfemur:expr, $rfemur:expr, $upperback:expr, $ltibia:expr, $rtibia:expr, $thorax:expr,
     $lfoot:expr, $rfoot:expr, $ltoes:expr, $rtoes:expr, $lowerneck:expr, $upperneck:expr, $head:expr,
     $lhumerus:expr, $rhumerus:expr, $lradius:expr, $rradius:expr, $lwrist:expr, $rwrist:expr) => {
        Rig {
            name: $name,
            metres_per_unit: $unit,
            trim_start: 0.0,
            joints: [
                &[($hip, 1.0)],
                &[($lfemur, 1.0)],
                &[($rfemur, 1.0)],
                &[($upperback, 1.0)],
                &[($ltibia, 1.0)],
                &[($rtibia, 1.0)],
                &[($upperback, 0.5), ($thorax, 0.5)],
                &[($lfoot, 1.0)],
                &[($rfoot, 1.0)],
                &[($thorax, 1.0)],
                &[($ltoes, 1.0)],
                &[($rtoes, 1.0)],
                &[($lowerneck, 0.5), ($upperneck, 0.5)],
                &[($thorax, 0.5), ($lhumerus, 0.5)],
                &[($thorax, 0.5), ($rhumerus, 0.5)],
                &[($head, 1.0)],
                &[($lhumerus, 1.0)],
                &[($rhumerus, 1.0)],
                &[($lradius, 1.0)],
                &[($rradius, 1.0)],
                &[($lwrist, 1.0)],
                &[($rwrist, 1.0)],
            ],
        }
    };
}

pub const CMU_ASF: Rig = asf_rig!(
    "cmu-asf",
    0.056444,
    "hip",
    "lfemur",
    "rfemur",
    "upperback",
    "ltibia",
    "rtibia",
    "thorax",
    "lfoot",
    "rfoot",
    "ltoes",
    "rtoes",
    "lowerneck",
    "upperneck",
    "head",
    "lhumerus",
    "rhumerus",
    "lradius",
    "rradius",
    "lwrist",
    "rwrist"
);

/// The same ASF skeleton with the joint names of later CMU conversions.
pub const CMU_ASF_NAMED: Rig = asf_rig!(
    "cmu-asf-named",
    0.056444,
    "Hips",
    "LeftUpLeg",
    "RightUpLeg",
    "Spine",
    "LeftLeg",
    "RightLeg",
    "Spine1",
    "LeftFoot",
    "RightFoot",
    "LeftToeBase",
    "RightToeBase",
    "Neck",
    "Neck1",
    "Head",
    "LeftArm",
    "RightArm",
    "LeftForeArm",
    "RightForeArm",
    "LeftHand",
    "RightHand"
);

/// The same skeleton read from ASF/AMC ([`super::amc`], already in metres; the root is `root`).
pub const VICON_AMC: Rig = asf_rig!(
    "vicon-asf-amc",
    1.0,
    "root",
    "lfemur",
    "rfemur",
    "upperback",
    "ltibia",
    "rtibia",
    "thorax",
    "lfoot",
    "rfoot",
    "ltoes",
    "rtoes",
    "lowerneck",
    "upperneck",
    "head",
    "lhumerus",
    "rhumerus",
    "lradius",
    "rradius",
    "lwrist",
    "rwrist"
);

/// Reallusion's Character Creator rig (`CC_Base_*`, centimetres) of the iClone
/// re-exports of CMU takes: the body joints by name; fingers, twist, share,
/// face and breast bones are ignored. The takes are said to begin with a T-pose
/// frame, but forward kinematics shows none (the first frame is as close to the
/// second as any later pair; `tests/retarget.rs`), so no frame is dropped.
pub const CC_BASE: Rig = Rig {
    name: "cc-base",
    metres_per_unit: 0.01,
    trim_start: 0.0,
    joints: [
        &[("CC_Base_Hip", 1.0)],
        &[("CC_Base_L_Thigh", 1.0)],
        &[("CC_Base_R_Thigh", 1.0)],
        &[("CC_Base_Waist", 1.0)],
        &[("CC_Base_L_Calf", 1.0)],
        &[("CC_Base_R_Calf", 1.0)],
        &[("CC_Base_Spine01", 1.0)],
        &[("CC_Base_L_Foot", 1.0)],
        &[("CC_Base_R_Foot", 1.0)],
        &[("CC_Base_Spine02", 1.0)],
        &[("CC_Base_L_ToeBase", 1.0)],
        &[("CC_Base_R_ToeBase", 1.0)],
        &[("CC_Base_NeckTwist01", 1.0)],
        &[("CC_Base_L_Clavicle", 1.0)],
        &[("CC_Base_R_Clavicle", 1.0)],
        &[("CC_Base_Head", 1.0)],
        &[("CC_Base_L_Upperarm", 1.0)],
        &[("CC_Base_R_Upperarm", 1.0)],
        &[("CC_Base_L_Forearm", 1.0)],
        &[("CC_Base_R_Forearm", 1.0)],
        &[("CC_Base_L_Hand", 1.0)],
        &[("CC_Base_R_Hand", 1.0)],
    ],
};

/// This project's own BVH export (`salad generate --out x.bvh`): the 22
/// HumanML3D joints by name, centimetres, so an exported motion can be
/// brought back as an edit's source.
pub const HUMANML3D_EXPORT: Rig = Rig {
    name: "humanml3d-export",
    metres_per_unit: 1.0 / crate::bvh::BVH_UNITS_PER_METRE,
    trim_start: 0.0,
    joints: [
        &[("pelvis", 1.0)],
        &[("left_hip", 1.0)],
        &[("right_hip", 1.0)],
        &[("spine1", 1.0)],
        &[("left_knee", 1.0)],
        &[("right_knee", 1.0)],
        &[("spine2", 1.0)],
        &[("left_ankle", 1.0)],
        &[("right_ankle", 1.0)],
        &[("spine3", 1.0)],
        &[("left_foot", 1.0)],
        &[("right_foot", 1.0)],
        &[("neck", 1.0)],
        &[("left_collar", 1.0)],
        &[("right_collar", 1.0)],
        &[("head", 1.0)],
        &[("left_shoulder", 1.0)],
        &[("right_shoulder", 1.0)],
        &[("left_elbow", 1.0)],
        &[("right_elbow", 1.0)],
        &[("left_wrist", 1.0)],
        &[("right_wrist", 1.0)],
    ],
};

pub const RIGS: [&Rig; 7] = [&BANDAI, &CMU_MB, &CMU_ASF, &CMU_ASF_NAMED, &VICON_AMC, &CC_BASE, &HUMANML3D_EXPORT];

/// The rig a BVH file uses, recognised by its joint names.
pub fn detect_rig(m: &BvhMotion) -> Result<&'static Rig, RigError> {
    RIGS.iter().copied().find(|r| r.matches(m)).ok_or_else(|| RigError::Unknown {
        nodes: m.names.len(),
        first: m.names.iter().take(8).cloned().collect::<Vec<_>>().join(", "),
        known: RIGS.map(|r| r.name).join(", "),
    })
}

/// A skeleton that no known rig maps onto the 22 joints.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RigError {
    #[error("unknown skeleton ({nodes} nodes: {first}, ...); known rigs: {known}")]
    Unknown { nodes: usize, first: String, known: String },
    #[error("rig {rig}: no joint {joint}")]
    MissingJoint { rig: &'static str, joint: String },
}

/// Linear resampling of joint positions from `src_fps` to `dst_fps`.
pub fn resample(frames: &[Pose], src_fps: f64, dst_fps: f64) -> Vec<Pose> {
    if frames.is_empty() {
        return vec![];
    }
    let duration = (frames.len() - 1) as f64 / src_fps;
    let n = (duration * dst_fps).floor() as usize + 1;
    (0..n)
        .map(|k| {
            let s = k as f64 / dst_fps * src_fps;
            let i = (s.floor() as usize).min(frames.len() - 1);
            let j = (i + 1).min(frames.len() - 1);
            let t = s - i as f64;
            frames[i].iter().zip(&frames[j]).map(|(a, b)| lerp(*a, *b, t)).collect()
        })
        .collect()
}
