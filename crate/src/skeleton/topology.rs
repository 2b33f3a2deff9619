//! Skeleton pooling hierarchy of SALAD's VAE: 22 joints → 12 → 7 body parts.
//! Groups overlap (a joint may feed several pooled joints); tables follow
//! `models/skeleton/pool.py` of the official code.

/// One level of the hierarchy: its joints, the edges of its graph, and for a
/// pooled level the groups of finer joints each pooled joint averages.
#[derive(Debug, Clone, Copy)]
pub struct PoolLevel {
    pub names: &'static [&'static str],
    pub edges: &'static [(usize, usize)],
    /// `groups[k]` lists the joints of the finer level pooled into joint k
    /// (empty for the finest level).
    pub groups: &'static [&'static [usize]],
}

impl PoolLevel {
    pub fn len(&self) -> usize {
        self.names.len()
    }
    pub fn is_empty(&self) -> bool {
        self.names.is_empty()
    }

    /// Neighbourhood of every joint, itself included (SkelConv's N(j)).
    pub fn neighbourhoods(&self) -> Vec<Vec<usize>> {
        let mut n: Vec<Vec<usize>> = (0..self.len()).map(|j| vec![j]).collect();
        for &(a, b) in self.edges {
            n[a].push(b);
            n[b].push(a);
        }
        for v in &mut n {
            v.sort_unstable();
        }
        n
    }

    /// Row-normalised adjacency with self loops: the mean over N(j), [J, J] row-major.
    pub fn mean_adjacency(&self) -> Vec<f32> {
        let j = self.len();
        let mut m = vec![0.0f32; j * j];
        for (r, nb) in self.neighbourhoods().iter().enumerate() {
            for &c in nb {
                m[r * j + c] = 1.0 / nb.len() as f32;
            }
        }
        m
    }

    /// STPool matrix [J_out, J_in] of this (pooled) level: each row averages its group.
    pub fn pool_matrix(&self, fine_len: usize) -> Vec<f32> {
        let mut m = vec![0.0f32; self.len() * fine_len];
        for (k, g) in self.groups.iter().enumerate() {
            for &j in g.iter() {
                m[k * fine_len + j] = 1.0 / g.len() as f32;
            }
        }
        m
    }

    /// STUnpool matrix [J_in, J_out]: 0/1, a fine joint sums the pooled joints containing it.
    pub fn unpool_matrix(&self, fine_len: usize) -> Vec<f32> {
        let k_len = self.len();
        let mut m = vec![0.0f32; fine_len * k_len];
        for (k, g) in self.groups.iter().enumerate() {
            for &j in g.iter() {
                m[j * k_len + k] = 1.0;
            }
        }
        m
    }
}

/// The whole hierarchy, finest level first.
#[derive(Debug, Clone, Copy)]
pub struct Topology {
    pub levels: &'static [PoolLevel],
}

impl Topology {
    /// Body parts of the latent (the coarsest level).
    pub fn body_parts(&self) -> &'static [&'static str] {
        self.levels[self.levels.len() - 1].names
    }
}

pub const HUMANML3D_TOPOLOGY: Topology = Topology {
    levels: &[
        PoolLevel {
            names: super::HUMANML3D.joint_names,
            // The kinematic tree.
            edges: &[
                (0, 1),
                (0, 2),
                (0, 3),
                (1, 4),
                (2, 5),
                (3, 6),
                (4, 7),
                (5, 8),
                (6, 9),
                (7, 10),
                (8, 11),
                (9, 12),
                (9, 13),
                (9, 14),
                (12, 15),
                (13, 16),
                (14, 17),
                (16, 18),
                (17, 19),
                (18, 20),
                (19, 21),
            ],
            groups: &[],
        },
        PoolLevel {
            names: &[
                "root",
                "left_hip",
                "left_leg",
                "right_hip",
                "right_leg",
                "spine",
                "chest",
                "left_shoulder",
                "left_arm",
                "right_shoulder",
                "right_arm",
                "head",
            ],
            edges: &[(0, 1), (0, 3), (0, 5), (1, 2), (3, 4), (5, 6), (6, 7), (6, 9), (6, 11), (7, 8), (9, 10)],
            groups: &[
                &[0, 1, 2, 3],
                &[0, 1, 4],
                &[4, 7, 10],
                &[0, 2, 5],
                &[5, 8, 11],
                &[0, 3, 6, 9],
                &[9, 6, 12, 13, 14],
                &[9, 13, 16],
                &[16, 18, 20],
                &[9, 14, 17],
                &[17, 19, 21],
                &[9, 12, 15],
            ],
        },
        PoolLevel {
            names: &["root", "left_leg", "right_leg", "spine", "left_arm", "right_arm", "head"],
            edges: &[(0, 1), (0, 2), (0, 3), (3, 4), (3, 5), (3, 6)],
            groups: &[&[0, 1, 3, 5], &[0, 1, 2], &[0, 3, 4], &[0, 5, 6], &[6, 7, 8], &[6, 9, 10], &[6, 11]],
        },
    ],
};

/// Counterpart of every body part (left/right arm and leg swapped), for mirroring.
pub const BODY_PART_MIRROR: [usize; 7] = [0, 2, 1, 3, 5, 4, 6];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn print_and_check_tables() {
        for (i, l) in HUMANML3D_TOPOLOGY.levels.iter().enumerate() {
            println!("level {i}: {} joints", l.len());
            for (k, n) in l.names.iter().enumerate() {
                let g = l.groups.get(k).map(|g| format!("{g:?}")).unwrap_or_default();
                println!("  {k:2} {n:15} {g}");
            }
            // A tree: J-1 edges, every joint reachable.
            assert_eq!(l.edges.len(), l.len() - 1);
            if i > 0 {
                let fine = HUMANML3D_TOPOLOGY.levels[i - 1].len();
                assert_eq!(l.groups.len(), l.len());
                let covered: std::collections::BTreeSet<usize> =
                    l.groups.iter().flat_map(|g| g.iter().copied()).collect();
                assert_eq!(covered.len(), fine, "every finer joint is pooled somewhere");
            }
        }
        assert_eq!(HUMANML3D_TOPOLOGY.body_parts().len(), 7);
    }

    #[test]
    fn mean_adjacency_rows_sum_to_one() {
        let l = &HUMANML3D_TOPOLOGY.levels[0];
        let m = l.mean_adjacency();
        for r in 0..l.len() {
            let s: f32 = m[r * l.len()..(r + 1) * l.len()].iter().sum();
            assert!((s - 1.0).abs() < 1e-6);
        }
        // spine3 (9) has neighbours 6, 12, 13, 14 and itself.
        assert!((m[9 * 22 + 13] - 0.2).abs() < 1e-7);
    }
}
