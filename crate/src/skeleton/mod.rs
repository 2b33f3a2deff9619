//! Skeletons as data: joint names, kinematic chains, raw offsets and the
//! joint indices that the motion representation singles out.
//!
//! The HumanML3D 22-joint skeleton follows `paramUtil.py` of HumanML3D
//! (SMPL joint order without the hands).

pub mod topology;

pub use topology::{PoolLevel, Topology, HUMANML3D_TOPOLOGY};

/// A skeleton described as tables, so that another one (KIT-ML's 21 joints)
/// is a new constant, not new code.
#[derive(Debug, Clone, Copy)]
pub struct Skeleton {
    pub name: &'static str,
    pub joint_names: &'static [&'static str],
    /// Kinematic chains; each starts at a joint already placed (the root first).
    pub chains: &'static [&'static [usize]],
    /// Unit direction of each bone in the rest pose (`t2m_raw_offsets`).
    pub raw_offsets: &'static [[f64; 3]],
    /// Bone lengths of the reference skeleton every clip is retargeted to (metres).
    pub target_bone_lengths: &'static [f64],
    /// Left/right counterpart of every joint (itself on the midline).
    pub mirror: &'static [usize],
    /// Right hip, left hip, right shoulder, left shoulder: the facing direction.
    pub face_joints: [usize; 4],
    /// Foot (ankle, toe) joints of the left and right side, for contact labels.
    pub feet_left: [usize; 2],
    pub feet_right: [usize; 2],
    /// Joints whose features carry a contact label, in the order of the four
    /// contact channels: left foot, left toe, right foot, right toe.
    pub contact_joints: [usize; 4],
    /// Lower-leg joints whose offsets measure leg length for retargeting.
    pub leg_joints: [usize; 2],
}

impl Skeleton {
    pub fn num_joints(&self) -> usize {
        self.joint_names.len()
    }

    /// Parent of every joint (`None` for the root), read off the chains.
    pub fn parents(&self) -> Vec<Option<usize>> {
        let mut parents = vec![None; self.num_joints()];
        for chain in self.chains {
            for w in chain.windows(2) {
                parents[w[1]] = Some(w[0]);
            }
        }
        parents
    }

    /// Reference offsets: bone length times rest direction.
    pub fn target_offsets(&self) -> Vec<[f64; 3]> {
        self.raw_offsets.iter().zip(self.target_bone_lengths).map(|(d, l)| [d[0] * l, d[1] * l, d[2] * l]).collect()
    }

    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joint_names.iter().position(|n| *n == name)
    }

    /// Dimension of the HumanML3D feature vector: 4 + 3(J-1) + 6(J-1) + 3J + 4.
    pub fn feature_dim(&self) -> usize {
        12 * self.num_joints() - 1
    }
}

pub const HUMANML3D: Skeleton = Skeleton {
    name: "humanml3d",
    joint_names: &[
        "pelvis",
        "left_hip",
        "right_hip",
        "spine1",
        "left_knee",
        "right_knee",
        "spine2",
        "left_ankle",
        "right_ankle",
        "spine3",
        "left_foot",
        "right_foot",
        "neck",
        "left_collar",
        "right_collar",
        "head",
        "left_shoulder",
        "right_shoulder",
        "left_elbow",
        "right_elbow",
        "left_wrist",
        "right_wrist",
    ],
    chains: &[&[0, 2, 5, 8, 11], &[0, 1, 4, 7, 10], &[0, 3, 6, 9, 12, 15], &[9, 14, 17, 19, 21], &[9, 13, 16, 18, 20]],
    raw_offsets: &[
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [-1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, -1.0, 0.0],
        [0.0, -1.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, -1.0, 0.0],
        [0.0, -1.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, 0.0, 1.0],
        [0.0, 0.0, 1.0],
        [0.0, 1.0, 0.0],
        [1.0, 0.0, 0.0],
        [-1.0, 0.0, 0.0],
        [0.0, 0.0, 1.0],
        [0.0, -1.0, 0.0],
        [0.0, -1.0, 0.0],
        [0.0, -1.0, 0.0],
        [0.0, -1.0, 0.0],
        [0.0, -1.0, 0.0],
        [0.0, -1.0, 0.0],
    ],
    // Bone lengths of HumanML3D's target skeleton (clip 000021), read off the
    // reference clip 012314, whose joints were retargeted to it; the test
    // `target_bones_match_reference` checks them against the fixture.
    target_bone_lengths: &[
        0.0, 0.103074, 0.109883, 0.131568, 0.393623, 0.390188, 0.143190, 0.432433, 0.425643, 0.057365, 0.143382,
        0.149419, 0.219360, 0.137487, 0.143383, 0.103039, 0.131614, 0.122984, 0.256840, 0.263092, 0.266012, 0.269876,
    ],
    mirror: &[0, 2, 1, 3, 5, 4, 6, 8, 7, 9, 11, 10, 12, 14, 13, 15, 17, 16, 19, 18, 21, 20],
    face_joints: [2, 1, 17, 16],
    feet_left: [7, 10],
    feet_right: [8, 11],
    contact_joints: [7, 10, 8, 11],
    leg_joints: [5, 8],
};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parents_follow_chains() {
        let p = HUMANML3D.parents();
        assert_eq!(p[0], None);
        assert_eq!(p[12], Some(9));
        assert_eq!(p[16], Some(13));
        assert_eq!(p[21], Some(19));
        assert_eq!(HUMANML3D.feature_dim(), 263);
    }

    #[test]
    fn mirror_is_an_involution_that_swaps_sides() {
        let s = &HUMANML3D;
        for (j, &m) in s.mirror.iter().enumerate() {
            assert_eq!(s.mirror[m], j);
            let (a, b) = (s.joint_names[j], s.joint_names[m]);
            if a.starts_with("left_") {
                assert_eq!(b, a.replacen("left_", "right_", 1));
            } else if !a.starts_with("right_") {
                assert_eq!(j, m);
            }
        }
    }
}
