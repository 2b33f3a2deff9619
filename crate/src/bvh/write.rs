//! BVH export of a motion on a tree skeleton: joint rotations are solved
//! from positions, so that standard tools (Blender, MotionBuilder) play it.
//!
//! Rotations are swings from a rest pose: for a joint with one child, the
//! shortest rotation taking the rest bone to the current bone; for a joint
//! with several children (pelvis, chest), the rotation between two frames,
//! each built from the bone along the spine and the left-minus-right bone
//! difference. The rest pose is upright and faces +Z, with bone lengths and
//! the pelvis/chest geometry of the first frame, so a motion whose bones
//! keep their lengths (every canonical HumanML3D clip) round-trips exactly.

use crate::motion::quat::*;
use crate::skeleton::Skeleton;

/// BVH is written in centimetres, as most motion-capture files are.
pub const BVH_UNITS_PER_METRE: f64 = 100.0;

const EULER_ORDER: [usize; 3] = [2, 1, 0];
const CHANNEL_NAMES: [&str; 3] = ["Xrotation", "Yrotation", "Zrotation"];

pub(crate) struct Tree {
    pub parents: Vec<Option<usize>>,
    pub children: Vec<Vec<usize>>,
}

impl Tree {
    fn new(skel: &Skeleton) -> Self {
        let parents = skel.parents();
        let mut children = vec![vec![]; parents.len()];
        for (j, p) in parents.iter().enumerate() {
            if let Some(p) = p {
                children[*p].push(j);
            }
        }
        Tree { parents, children }
    }

    /// Every joint after its parent (HumanML3D's order already is; other skeletons need not be).
    pub fn parent_first(&self) -> Vec<usize> {
        let mut order: Vec<usize> = (0..self.parents.len()).collect();
        order.sort_by_key(|&j| depth(&self.parents, j));
        order
    }

    /// For a branching joint: the child continuing the spine (the one whose
    /// rest direction is +Y) and the left and right children.
    fn branch(&self, skel: &Skeleton, j: usize) -> (usize, usize, usize) {
        let kids = &self.children[j];
        let up = *kids.iter().find(|&&c| skel.raw_offsets[c][1] > 0.5).unwrap_or(&kids[0]);
        let left = *kids.iter().find(|&&c| skel.raw_offsets[c][0] > 0.5).unwrap_or(&kids[1]);
        let right = *kids.iter().find(|&&c| skel.raw_offsets[c][0] < -0.5).unwrap_or(&kids[kids.len() - 1]);
        (up, left, right)
    }
}

/// Orthonormal frame (as a quaternion) whose first axis is `a` and second lies in the plane of a and b.
fn frame(a: Vec3, b: Vec3) -> Quat {
    let e1 = normalize(a);
    let e2 = normalize(sub(b, scale(e1, dot(b, e1))));
    let e3 = cross(e1, e2);
    from_matrix([[e1[0], e2[0], e3[0]], [e1[1], e2[1], e3[1]], [e1[2], e2[2], e3[2]]])
}

/// Rest-pose offsets of every joint in its parent's frame (metres).
fn rest_offsets(skel: &Skeleton, tree: &Tree, first: &[Vec3]) -> Vec<Vec3> {
    let mut rest: Vec<Vec3> = (0..skel.num_joints())
        .map(|j| match tree.parents[j] {
            None => [0.0; 3],
            Some(p) => scale(skel.raw_offsets[j], norm(sub(first[j], first[p]))),
        })
        .collect();
    for j in 0..skel.num_joints() {
        if tree.children[j].len() > 1 {
            let (up, l, r) = tree.branch(skel, j);
            let v = |c: usize| sub(first[c], first[j]);
            let f0 = frame(v(up), sub(v(l), v(r)));
            let f_rest = frame(skel.raw_offsets[up], sub(skel.raw_offsets[l], skel.raw_offsets[r]));
            let to_rest = qmul(f_rest, qinv(f0));
            for &c in &tree.children[j] {
                rest[c] = qrot(to_rest, v(c));
            }
        }
    }
    rest
}

/// Global rotation of every joint in one frame.
fn global_rotations(skel: &Skeleton, tree: &Tree, rest: &[Vec3], p: &[Vec3]) -> Vec<Quat> {
    let mut g = vec![IDENTITY; skel.num_joints()];
    for j in tree.parent_first() {
        let kids = &tree.children[j];
        g[j] = match kids.len() {
            0 => tree.parents[j].map(|q| g[q]).unwrap_or(IDENTITY),
            1 => qbetween(rest[kids[0]], sub(p[kids[0]], p[j])),
            _ => {
                let (up, l, r) = tree.branch(skel, j);
                let cur = frame(sub(p[up], p[j]), sub(p[l], p[r]));
                let rst = frame(rest[up], sub(rest[l], rest[r]));
                qmul(cur, qinv(rst))
            }
        };
    }
    g
}

fn depth(parents: &[Option<usize>], mut j: usize) -> usize {
    let mut d = 0;
    while let Some(p) = parents[j] {
        j = p;
        d += 1;
    }
    d
}

/// Why a motion cannot be written to a file.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    #[error("cannot write a motion with no frames")]
    NoFrames,
    #[error("frame {frame} has {got} joints, the skeleton {want}")]
    JointCount { frame: usize, got: usize, want: usize },
    #[error("frame {frame}: positions contain NaN or infinity")]
    NotFinite { frame: usize },
    #[error("frame rate must be positive, got {0}")]
    FrameRate(f64),
}

/// A motion solved into a rest pose and per-frame local joint rotations:
/// what both BVH and glTF store.
pub(crate) struct Solved {
    pub tree: Tree,
    /// Rest offset of every joint in its parent's frame (metres; the root's is zero).
    pub rest: Vec<Vec3>,
    /// [frame][joint] rotation relative to the parent (the root's: global).
    pub local: Vec<Vec<Quat>>,
    /// [frame] root position (metres).
    pub root: Vec<Vec3>,
}

pub(crate) fn solve(skel: &Skeleton, frames: &[Vec<Vec3>], fps: f64) -> Result<Solved, ExportError> {
    if frames.is_empty() {
        return Err(ExportError::NoFrames);
    }
    if let Some(f) = frames.iter().position(|p| p.len() != skel.num_joints()) {
        return Err(ExportError::JointCount { frame: f, got: frames[f].len(), want: skel.num_joints() });
    }
    if let Some(f) = frames.iter().position(|p| p.iter().flatten().any(|v| !v.is_finite())) {
        return Err(ExportError::NotFinite { frame: f });
    }
    if !(fps > 0.0 && fps.is_finite()) {
        return Err(ExportError::FrameRate(fps));
    }
    let tree = Tree::new(skel);
    let rest = rest_offsets(skel, &tree, &frames[0]);
    let local = frames
        .iter()
        .map(|p| {
            let g = global_rotations(skel, &tree, &rest, p);
            (0..skel.num_joints())
                .map(|j| match tree.parents[j] {
                    None => g[j],
                    Some(q) => qmul(qinv(g[q]), g[j]),
                })
                .collect()
        })
        .collect();
    let root = frames.iter().map(|p| p[0]).collect();
    Ok(Solved { tree, rest, local, root })
}

/// Write frames × joints positions (metres, Y up) as BVH text at `fps`.
pub fn write_bvh(skel: &Skeleton, frames: &[Vec<Vec3>], fps: f64) -> Result<String, ExportError> {
    let s = solve(skel, frames, fps)?;
    let tree = &s.tree;
    let u = BVH_UNITS_PER_METRE;
    let mut out = String::from("HIERARCHY\n");
    write_joint(&mut out, skel, tree, &s.rest, 0, 0);
    out += &format!("MOTION\nFrames: {}\nFrame Time: {:.6}\n", frames.len(), 1.0 / fps);
    let order = bvh_order(tree, 0);
    for (root, local) in s.root.iter().zip(&s.local) {
        let mut vals: Vec<f64> = scale(*root, u).to_vec();
        for &j in &order {
            vals.extend(to_euler_deg(local[j], EULER_ORDER));
        }
        let line: Vec<String> = vals.iter().map(|v| format!("{v:.5}")).collect();
        out += &line.join(" ");
        out.push('\n');
    }
    Ok(out)
}

/// Joints in the order the hierarchy lists them (depth first).
fn bvh_order(tree: &Tree, j: usize) -> Vec<usize> {
    let mut v = vec![j];
    for &c in &tree.children[j] {
        v.extend(bvh_order(tree, c));
    }
    v
}

fn write_joint(out: &mut String, skel: &Skeleton, tree: &Tree, rest: &[Vec3], j: usize, level: usize) {
    let pad = "  ".repeat(level);
    let o = scale(rest[j], BVH_UNITS_PER_METRE);
    let rot: Vec<&str> = EULER_ORDER.iter().map(|&a| CHANNEL_NAMES[a]).collect();
    if tree.parents[j].is_none() {
        *out += &format!("ROOT {}\n{pad}{{\n", skel.joint_names[j]);
        *out += &format!("{pad}  OFFSET {:.5} {:.5} {:.5}\n", o[0], o[1], o[2]);
        *out += &format!("{pad}  CHANNELS 6 Xposition Yposition Zposition {}\n", rot.join(" "));
    } else {
        *out += &format!("{pad}JOINT {}\n{pad}{{\n", skel.joint_names[j]);
        *out += &format!("{pad}  OFFSET {:.5} {:.5} {:.5}\n", o[0], o[1], o[2]);
        *out += &format!("{pad}  CHANNELS 3 {}\n", rot.join(" "));
    }
    if tree.children[j].is_empty() {
        // A short end bone along the rest direction, for display.
        let e = scale(skel.raw_offsets[j], 5.0);
        *out +=
            &format!("{pad}  End Site\n{pad}  {{\n{pad}    OFFSET {:.5} {:.5} {:.5}\n{pad}  }}\n", e[0], e[1], e[2]);
    }
    for &c in &tree.children[j] {
        write_joint(out, skel, tree, rest, c, level + 1);
    }
    *out += &format!("{pad}}}\n");
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::skeleton::HUMANML3D;

    /// A canonical motion: the reference skeleton posed by rotations (turning
    /// `turn` radians a frame), so its bones keep their lengths.
    pub(crate) fn canonical_motion(frames: usize, turn: f64) -> Vec<Vec<Vec3>> {
        let s = &HUMANML3D;
        let off = s.target_offsets();
        (0..frames)
            .map(|t| {
                let a = t as f64 * turn;
                let mut q = vec![IDENTITY; 22];
                q[0] = qyaw(a);
                q[16] = from_axis_angle([0.0, 0.0, 1.0], 0.3 + a);
                q[4] = from_axis_angle([1.0, 0.0, 0.0], -0.5 * a);
                q[18] = from_axis_angle([1.0, 0.0, 0.0], 0.8);
                let root = vec![[0.1 * t as f64, 0.9, 0.05 * t as f64]];
                crate::motion::kinematics::forward_kinematics(s, &[q], &root, &off).remove(0)
            })
            .collect()
    }

    #[test]
    fn round_trip_through_a_parser() {
        let s = &HUMANML3D;
        let frames = canonical_motion(10, 0.2);
        let text = write_bvh(s, &frames, 20.0).unwrap();
        let m = super::super::read_bytes(text.as_bytes()).unwrap();
        assert_eq!(m.frames(), 10);
        assert!((m.frame_time - 0.05).abs() < 1e-6);
        let mut max = 0f64;
        for (f, p) in frames.iter().enumerate() {
            for (j, name) in s.joint_names.iter().enumerate() {
                let n = m.node(name).unwrap();
                let back = scale(m.positions[f][n], 1.0 / BVH_UNITS_PER_METRE);
                max = max.max(norm(sub(back, p[j])));
            }
        }
        println!("BVH round trip max error {max:.2e} m");
        assert!(max < 1e-4, "{max}");
    }

    #[test]
    fn bad_input_is_an_error() {
        let s = &HUMANML3D;
        assert!(write_bvh(s, &[], 20.0).is_err());
        assert!(write_bvh(s, &[vec![[0.0; 3]; 21]], 20.0).is_err());
        assert!(write_bvh(s, &[vec![[f64::NAN; 3]; 22]], 20.0).is_err());
    }
}
