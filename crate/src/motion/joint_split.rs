//! SALAD's joint-wise view of the features (`MotionEncoder` / `MotionDecoder`
//! of the official VAE): the root gets its 4 root channels and its local
//! velocity (7); every other joint its ric position, 6D rotation and local
//! velocity (12), plus its contact label for the four foot joints (13).
//!
//! The split is a permutation of the feature indices, so splitting is a
//! gather and merging the inverse scatter.

use super::features::Layout;
use crate::skeleton::Skeleton;

/// Feature indices of every joint, in the order the joint's MLP reads them.
pub fn joint_indices(skel: &Skeleton) -> Vec<Vec<usize>> {
    let l = Layout::new(skel.num_joints());
    let (ric, rot, vel, contact) = (l.ric().start, l.rot().start, l.vel().start, l.contact().start);
    (0..skel.num_joints())
        .map(|j| {
            let mut idx: Vec<usize> = if j == 0 {
                (0..4).chain(vel..vel + 3).collect()
            } else {
                let r = ric + 3 * (j - 1);
                let o = rot + 6 * (j - 1);
                let v = vel + 3 * j;
                (r..r + 3).chain(o..o + 6).chain(v..v + 3).collect()
            };
            if let Some(c) = skel.contact_joints.iter().position(|&cj| cj == j) {
                idx.push(contact + c);
            }
            idx
        })
        .collect()
}

/// Input width of every joint's MLP: 7, 12 or 13.
pub fn joint_dims(skel: &Skeleton) -> Vec<usize> {
    joint_indices(skel).iter().map(Vec::len).collect()
}

/// Split one feature row into per-joint vectors.
pub fn split(skel: &Skeleton, row: &[f32]) -> Vec<Vec<f32>> {
    joint_indices(skel).iter().map(|idx| idx.iter().map(|&i| row[i]).collect()).collect()
}

/// Merge per-joint vectors back into one feature row.
pub fn merge(skel: &Skeleton, parts: &[Vec<f32>]) -> Vec<f32> {
    let mut row = vec![0.0; skel.feature_dim()];
    for (idx, part) in joint_indices(skel).iter().zip(parts) {
        for (&i, &v) in idx.iter().zip(part) {
            row[i] = v;
        }
    }
    row
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::skeleton::HUMANML3D;

    #[test]
    fn split_is_a_permutation_and_merge_inverts_it() {
        let s = &HUMANML3D;
        let dims = joint_dims(s);
        assert_eq!(dims[0], 7);
        for (j, &d) in dims.iter().enumerate().skip(1) {
            assert_eq!(d, if s.contact_joints.contains(&j) { 13 } else { 12 });
        }
        let mut all: Vec<usize> = joint_indices(s).concat();
        all.sort_unstable();
        assert_eq!(all, (0..263).collect::<Vec<_>>());
        let row: Vec<f32> = (0..263).map(|i| i as f32 * 0.5 - 7.0).collect();
        assert_eq!(merge(s, &split(s, &row)), row);
    }

    #[test]
    fn layout_matches_official_split() {
        let s = &HUMANML3D;
        let idx = joint_indices(s);
        // Root: root data 0..4 and its velocity at 4 + 63 + 126 = 193.
        assert_eq!(idx[0], vec![0, 1, 2, 3, 193, 194, 195]);
        // Left foot (7): ric 4+18.., rot 67+36.., vel 193+21.., contact 259.
        assert_eq!(idx[7], vec![22, 23, 24, 103, 104, 105, 106, 107, 108, 214, 215, 216, 259]);
        // Right toe (11) carries the last contact channel.
        assert_eq!(*idx[11].last().unwrap(), 262);
    }
}
