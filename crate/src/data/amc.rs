//! Acclaim ASF/AMC motion capture (CMU's and HDM05's own format): a skeleton
//! file (`.asf`: bone directions and lengths in a rest pose, rotation axes,
//! degrees of freedom, the hierarchy) and a motion file (`.amc`: per frame,
//! the root's translation and rotation and each bone's rotation values).
//!
//! No maintained crate reads this format (crates.io has no ASF/AMC parser
//! with forward kinematics), so it is written here after the Acclaim
//! specification and the reading of CMU's own `amc2bvh`: a bone's global
//! rotation is `P · C · M · C⁻¹` (P the parent's, C the bone's `axis`
//! rotation, M its motion rotation composed in the order its dofs are listed,
//! the first listed applied first), and the bone's end lies `length · direction`
//! past its start, the direction turned by that global rotation.
//!
//! The result is a [`BvhMotion`] in metres whose nodes sit where a BVH
//! conversion of the same skeleton puts its joints: `root`, then each bone at
//! its start (its parent's end), and `<bone>/End` at the end of a leaf bone.

use crate::bvh::BvhMotion;
use crate::motion::quat::*;
use std::collections::HashMap;
use std::path::Path;

/// An ASF or AMC file that could not be read, naming the file and, where it
/// applies, the 1-based line.
#[derive(Debug, thiserror::Error)]
pub enum AmcError {
    #[error("{file}: {source}")]
    Io { file: String, source: std::io::Error },
    #[error("{file}:{line}: {msg}")]
    Syntax { file: String, line: usize, msg: String },
    #[error("{file}: {msg}")]
    Invalid { file: String, msg: String },
}

/// Metres per inch: Vicon's ASF lengths are inches scaled by `1 / :units length`.
const METRES_PER_INCH: f64 = 0.0254;

#[derive(Debug, Clone, Copy, PartialEq)]
enum Dof {
    Rot(usize),
    Trans(usize),
}

#[derive(Debug, Clone)]
struct Bone {
    name: String,
    direction: Vec3,
    length: f64,
    /// The `axis` rotation C.
    axis: Quat,
    dofs: Vec<Dof>,
    parent: Option<usize>,
}

/// A parsed `.asf` skeleton.
#[derive(Debug, Clone)]
pub struct AsfSkeleton {
    bones: Vec<Bone>,
    root_order: Vec<Dof>,
    root_axis: Quat,
    /// Metres per file length unit.
    metres_per_unit: f64,
    degrees: bool,
}

impl AsfSkeleton {
    pub fn bone_names(&self) -> impl Iterator<Item = &str> {
        self.bones.iter().map(|b| b.name.as_str())
    }
}

fn decode(bytes: &[u8], file: &str) -> Result<String, AmcError> {
    let raw = crate::bvh::gunzip_if_compressed(bytes)
        .map_err(|e| AmcError::Invalid { file: file.into(), msg: e.to_string() })?;
    // HDM05's headers carry Latin-1 paths in comments: decode lossily, the numbers are ASCII.
    Ok(String::from_utf8_lossy(&raw).into_owned())
}

/// Lines without `\r`, trimmed, with 1-based numbers; blank lines and `#` comments dropped.
fn lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.lines().enumerate().map(|(i, l)| (i + 1, l.trim())).filter(|(_, l)| !l.is_empty() && !l.starts_with('#'))
}

fn axis_index(c: char) -> Option<usize> {
    match c.to_ascii_uppercase() {
        'X' => Some(0),
        'Y' => Some(1),
        'Z' => Some(2),
        _ => None,
    }
}

/// Rotations applied in `order` (the first applied first): R = R_last ··· R_first.
fn compose(order: &[usize], degrees: &[f64], in_degrees: bool) -> Quat {
    order.iter().zip(degrees).fold(IDENTITY, |q, (&a, &v)| {
        let mut e = [0.0; 3];
        e[a] = 1.0;
        qmul(from_axis_angle(e, if in_degrees { v.to_radians() } else { v }), q)
    })
}

struct Ctx<'a> {
    file: &'a str,
}

impl Ctx<'_> {
    fn err(&self, line: usize, msg: impl Into<String>) -> AmcError {
        AmcError::Syntax { file: self.file.into(), line, msg: msg.into() }
    }
    fn num(&self, line: usize, s: &str) -> Result<f64, AmcError> {
        s.parse::<f64>().ok().filter(|v| v.is_finite()).ok_or_else(|| self.err(line, format!("{s:?} is not a number")))
    }
    fn nums(&self, line: usize, words: &[&str], n: usize, what: &str) -> Result<Vec<f64>, AmcError> {
        if words.len() < n {
            return Err(self.err(line, format!("{what} needs {n} numbers, found {}", words.len())));
        }
        words[..n].iter().map(|w| self.num(line, w)).collect()
    }
    fn order(&self, line: usize, s: &str) -> Result<Vec<usize>, AmcError> {
        let o: Option<Vec<usize>> = s.chars().map(axis_index).collect();
        o.filter(|o| o.len() == 3)
            .ok_or_else(|| self.err(line, format!("rotation order {s:?} is not three of X, Y, Z")))
    }
}

fn parse_dof(w: &str) -> Option<Dof> {
    let w = w.to_ascii_lowercase();
    let axis = axis_index(w.chars().nth(1)?)?;
    match (w.len(), w.as_bytes()[0]) {
        (2, b'r') => Some(Dof::Rot(axis)),
        (2, b't') => Some(Dof::Trans(axis)),
        _ => None,
    }
}

/// Parse an `.asf` skeleton.
pub fn parse_asf(text: &str, file: &str) -> Result<AsfSkeleton, AmcError> {
    let cx = Ctx { file };
    let mut section = String::new();
    let mut length_unit = 1.0;
    let mut degrees = true;
    let mut root_order = Vec::new();
    let (mut root_axis_order, mut root_orientation) = (vec![0, 1, 2], [0.0; 3]);
    let mut bones: Vec<Bone> = Vec::new();
    let mut current: Option<(usize, Bone)> = None;
    let mut hierarchy: Vec<(usize, String, Vec<String>)> = Vec::new();
    for (ln, line) in lines(text) {
        let words: Vec<&str> = line.split_whitespace().collect();
        if let Some(s) = words[0].strip_prefix(':') {
            section = s.to_ascii_lowercase();
            continue;
        }
        let key = words[0].to_ascii_lowercase();
        match section.as_str() {
            "units" => match key.as_str() {
                "length" => {
                    length_unit = cx.nums(ln, &words[1..], 1, "length")?[0];
                    if length_unit <= 0.0 {
                        return Err(cx.err(ln, "the length unit must be positive"));
                    }
                }
                "angle" => {
                    degrees = match words.get(1).map(|s| s.to_ascii_lowercase()).as_deref() {
                        Some("deg") => true,
                        Some("rad") => false,
                        other => return Err(cx.err(ln, format!("angle unit {other:?} is neither deg nor rad"))),
                    }
                }
                _ => {}
            },
            "root" => match key.as_str() {
                "order" => {
                    root_order = words[1..]
                        .iter()
                        .map(|w| {
                            parse_dof(w).ok_or_else(|| {
                                cx.err(ln, format!("root channel {w:?} is not one of TX TY TZ RX RY RZ"))
                            })
                        })
                        .collect::<Result<_, _>>()?;
                }
                "axis" => root_axis_order = cx.order(ln, words.get(1).copied().unwrap_or(""))?,
                "orientation" => {
                    let v = cx.nums(ln, &words[1..], 3, "orientation")?;
                    root_orientation = [v[0], v[1], v[2]];
                }
                _ => {}
            },
            "bonedata" => {
                if key == "begin" {
                    if current.is_some() {
                        return Err(cx.err(ln, "'begin' inside a bone: the previous bone has no 'end'"));
                    }
                    current = Some((
                        ln,
                        Bone {
                            name: String::new(),
                            direction: [0.0; 3],
                            length: 0.0,
                            axis: IDENTITY,
                            dofs: vec![],
                            parent: None,
                        },
                    ));
                    continue;
                }
                if key == "end" {
                    let (start, b) = current.take().ok_or_else(|| cx.err(ln, "'end' without 'begin'"))?;
                    if b.name.is_empty() {
                        return Err(cx.err(start, "bone without a name"));
                    }
                    if bones.iter().any(|o| o.name == b.name) || b.name == "root" {
                        return Err(cx.err(start, format!("bone {:?} defined twice", b.name)));
                    }
                    bones.push(b);
                    continue;
                }
                let Some((_, b)) = current.as_mut() else {
                    return Err(cx.err(ln, format!("{key:?} outside a begin/end bone block")));
                };
                match key.as_str() {
                    "name" => b.name = words.get(1).ok_or_else(|| cx.err(ln, "name without a value"))?.to_string(),
                    "direction" => {
                        let v = cx.nums(ln, &words[1..], 3, "direction")?;
                        let d = [v[0], v[1], v[2]];
                        // Zero-length bones (a direction of zeros) exist; keep them as points.
                        b.direction = if norm(d) > 0.0 { normalize(d) } else { d };
                    }
                    "length" => {
                        b.length = cx.nums(ln, &words[1..], 1, "length")?[0];
                        if b.length < 0.0 {
                            return Err(cx.err(ln, "negative bone length"));
                        }
                    }
                    "axis" => {
                        let v = cx.nums(ln, &words[1..], 3, "axis")?;
                        let order = cx.order(ln, words.get(4).copied().unwrap_or(""))?;
                        // The three angles are given for X, Y and Z; the word says the order they apply in.
                        let per: Vec<f64> = order.iter().map(|&a| v[a]).collect();
                        b.axis = compose(&order, &per, degrees);
                    }
                    "dof" => {
                        b.dofs = words[1..]
                            .iter()
                            .filter(|w| !w.eq_ignore_ascii_case("l"))
                            .map(|w| {
                                parse_dof(w)
                                    .ok_or_else(|| cx.err(ln, format!("dof {w:?} is not one of rx ry rz tx ty tz")))
                            })
                            .collect::<Result<_, _>>()?;
                        if words[1..].iter().any(|w| w.eq_ignore_ascii_case("l")) {
                            return Err(cx.err(ln, "the length dof 'l' is not supported"));
                        }
                    }
                    _ => {} // id, limits (and their continuation lines), bodymass, cofmass
                }
            }
            "hierarchy" => {
                if key == "begin" || key == "end" {
                    continue;
                }
                hierarchy.push((ln, words[0].to_string(), words[1..].iter().map(|s| s.to_string()).collect()));
            }
            _ => {} // version, name, documentation
        }
    }
    if let Some((start, _)) = current {
        return Err(cx.err(start, "bone block without 'end'"));
    }
    if bones.is_empty() {
        return Err(AmcError::Invalid { file: file.into(), msg: "no :bonedata bones".into() });
    }
    if root_order.is_empty() {
        root_order = vec![Dof::Trans(0), Dof::Trans(1), Dof::Trans(2), Dof::Rot(0), Dof::Rot(1), Dof::Rot(2)];
    }
    let index: HashMap<String, usize> = bones.iter().enumerate().map(|(i, b)| (b.name.clone(), i)).collect();
    let mut has_parent = vec![false; bones.len()];
    for (ln, parent, children) in &hierarchy {
        let p = if parent == "root" {
            None
        } else {
            Some(*index.get(parent).ok_or_else(|| cx.err(*ln, format!("unknown bone {parent:?} in :hierarchy")))?)
        };
        for c in children {
            let i = *index.get(c).ok_or_else(|| cx.err(*ln, format!("unknown bone {c:?} in :hierarchy")))?;
            if has_parent[i] {
                return Err(cx.err(*ln, format!("bone {c:?} has two parents")));
            }
            has_parent[i] = true;
            bones[i].parent = p;
        }
    }
    if let Some(b) = bones.iter().zip(&has_parent).find(|(_, h)| !**h) {
        return Err(AmcError::Invalid { file: file.into(), msg: format!("bone {:?} is not in :hierarchy", b.0.name) });
    }
    // Every chain must reach the root (no cycles).
    for (i, b) in bones.iter().enumerate() {
        let (mut p, mut steps) = (b.parent, 0);
        while let Some(j) = p {
            steps += 1;
            if steps > bones.len() {
                return Err(AmcError::Invalid {
                    file: file.into(),
                    msg: format!("bone {:?} is in a cycle of :hierarchy", bones[i].name),
                });
            }
            p = bones[j].parent;
        }
    }
    let per: Vec<f64> = root_axis_order.iter().map(|&a| root_orientation[a]).collect();
    Ok(AsfSkeleton {
        root_axis: compose(&root_axis_order, &per, degrees),
        bones,
        root_order,
        metres_per_unit: METRES_PER_INCH / length_unit,
        degrees,
    })
}

/// Bones in an order where every parent comes before its children (depth first, file order).
fn topological(skel: &AsfSkeleton) -> Vec<usize> {
    fn visit(skel: &AsfSkeleton, parent: Option<usize>, out: &mut Vec<usize>) {
        for (i, b) in skel.bones.iter().enumerate() {
            if b.parent == parent {
                out.push(i);
                visit(skel, Some(i), out);
            }
        }
    }
    let mut out = Vec::with_capacity(skel.bones.len());
    visit(skel, None, &mut out);
    out
}

/// One frame as read: the line of its number, the root's values, each bone's values.
type AmcFrame = (usize, Option<Vec<f64>>, Vec<Option<Vec<f64>>>);

/// Parse an `.amc` motion for `skel` and run forward kinematics at `fps`.
pub fn parse_amc(skel: &AsfSkeleton, text: &str, file: &str, fps: f64) -> Result<BvhMotion, AmcError> {
    let cx = Ctx { file };
    if !(fps > 0.0 && fps.is_finite()) {
        return Err(AmcError::Invalid { file: file.into(), msg: format!("frame rate {fps} must be positive") });
    }
    let index: HashMap<&str, usize> = skel.bones.iter().enumerate().map(|(i, b)| (b.name.as_str(), i)).collect();
    let mut degrees = skel.degrees;
    let mut frames: Vec<AmcFrame> = Vec::new();
    for (ln, line) in lines(text) {
        if let Some(h) = line.strip_prefix(':') {
            match h.trim().to_ascii_uppercase().as_str() {
                "DEGREES" => degrees = true,
                "RADIANS" => degrees = false,
                _ => {}
            }
            continue;
        }
        let words: Vec<&str> = line.split_whitespace().collect();
        if words.len() == 1 && words[0].bytes().all(|b| b.is_ascii_digit()) {
            frames.push((ln, None, vec![None; skel.bones.len()]));
            continue;
        }
        let Some(frame) = frames.last_mut() else {
            return Err(cx.err(ln, format!("{:?} before the first frame number", words[0])));
        };
        let (want, slot) = if words[0] == "root" {
            (skel.root_order.len(), &mut frame.1)
        } else {
            let i = *index.get(words[0]).ok_or_else(|| cx.err(ln, format!("unknown bone {:?}", words[0])))?;
            (skel.bones[i].dofs.len(), &mut frame.2[i])
        };
        if slot.is_some() {
            return Err(cx.err(ln, format!("{} given twice in one frame", words[0])));
        }
        if words.len() - 1 != want {
            return Err(cx.err(ln, format!("{} has {} values, its dofs need {want}", words[0], words.len() - 1)));
        }
        *slot = Some(cx.nums(ln, &words[1..], want, words[0])?);
    }
    if frames.is_empty() {
        return Err(AmcError::Invalid { file: file.into(), msg: "no frames".into() });
    }
    let order = topological(skel);
    // Nodes: root, every bone at its start, and an end site after each leaf bone.
    let mut names = vec!["root".to_string()];
    let mut parents = vec![None];
    let mut node_of_bone = vec![0usize; skel.bones.len()];
    let mut end_nodes = Vec::new();
    for &b in &order {
        node_of_bone[b] = names.len();
        names.push(skel.bones[b].name.clone());
        parents.push(Some(skel.bones[b].parent.map_or(0, |p| node_of_bone[p])));
        if !skel.bones.iter().any(|c| c.parent == Some(b)) {
            end_nodes.push((names.len(), b));
            names.push(format!("{}/End", skel.bones[b].name));
            parents.push(Some(node_of_bone[b]));
        }
    }
    let s = skel.metres_per_unit;
    let mut positions = Vec::with_capacity(frames.len());
    for (ln, root, values) in &frames {
        let root = root.as_ref().ok_or_else(|| cx.err(*ln, "frame without a root line"))?;
        let (mut t, mut rot_order, mut rot) = ([0.0; 3], Vec::new(), Vec::new());
        for (d, v) in skel.root_order.iter().zip(root) {
            match d {
                Dof::Trans(a) => t[*a] = *v,
                Dof::Rot(a) => {
                    rot_order.push(*a);
                    rot.push(*v);
                }
            }
        }
        let root_q = qmul(qmul(skel.root_axis, compose(&rot_order, &rot, degrees)), qinv(skel.root_axis));
        let root_pos = scale(t, s);
        let mut global = vec![IDENTITY; skel.bones.len()];
        let mut end = vec![[0.0; 3]; skel.bones.len()];
        let mut pos = vec![[0.0; 3]; names.len()];
        pos[0] = root_pos;
        for &b in &order {
            let bone = &skel.bones[b];
            let (pq, start) = match bone.parent {
                Some(p) => (global[p], end[p]),
                None => (root_q, root_pos),
            };
            let m = match &values[b] {
                Some(v) => {
                    let (mut axes, mut vals, mut off) = (Vec::new(), Vec::new(), [0.0; 3]);
                    for (d, x) in bone.dofs.iter().zip(v) {
                        match d {
                            Dof::Rot(a) => {
                                axes.push(*a);
                                vals.push(*x);
                            }
                            Dof::Trans(a) => off[*a] = *x,
                        }
                    }
                    if off != [0.0; 3] {
                        return Err(cx.err(*ln, format!("bone {}: translation dofs are not supported", bone.name)));
                    }
                    compose(&axes, &vals, degrees)
                }
                None if bone.dofs.is_empty() => IDENTITY,
                None => return Err(cx.err(*ln, format!("frame without a line for bone {}", bone.name))),
            };
            global[b] = qmul(qmul(qmul(pq, bone.axis), m), qinv(bone.axis));
            end[b] = add(start, scale(qrot(global[b], bone.direction), bone.length * s));
            pos[node_of_bone[b]] = start;
        }
        for &(n, b) in &end_nodes {
            pos[n] = end[b];
        }
        positions.push(pos);
    }
    Ok(BvhMotion { names, parents, frame_time: 1.0 / fps, positions })
}

fn read(path: &Path) -> Result<String, AmcError> {
    let file = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|source| AmcError::Io { file: file.clone(), source })?;
    decode(&bytes, &file)
}

/// Read a skeleton file (plain or gzip).
pub fn read_asf(path: &Path) -> Result<AsfSkeleton, AmcError> {
    parse_asf(&read(path)?, &path.display().to_string())
}

/// Read a motion file (plain or gzip) with its skeleton; `fps` is the capture rate
/// (AMC files do not store it).
pub fn read_files(asf: &Path, amc: &Path, fps: f64) -> Result<BvhMotion, AmcError> {
    let skel = read_asf(asf)?;
    parse_amc(&skel, &read(amc)?, &amc.display().to_string(), fps)
}

/// The same from bytes (a browser upload): `names` label the two inputs in errors.
pub fn read_bytes(asf: &[u8], amc: &[u8], fps: f64, names: (&str, &str)) -> Result<BvhMotion, AmcError> {
    let skel = parse_asf(&decode(asf, names.0)?, names.0)?;
    parse_amc(&skel, &decode(amc, names.1)?, names.1, fps)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two bones: a thigh straight down from the root and a shin below it that bends about x.
    const ASF: &str = ":version 1.10\r\n:units\r\n  length 1.0\r\n  angle deg\r\n:root\r\n   order TX TY TZ RX RY RZ\r\n   axis XYZ\r\n   position 0 0 0\r\n   orientation 0 0 0\r\n:bonedata\r\n  begin\r\n     id 1\r\n     name thigh\r\n     direction 0 -1 0\r\n     length 10\r\n     axis 0 0 0 XYZ\r\n    dof rx ry rz\r\n    limits (-160.0 20.0)\r\n           (-70.0 70.0)\r\n           (-60.0 70.0)\r\n  end\r\n  begin\r\n     id 2\r\n     name shin\r\n     direction 0 -1 0\r\n     length 5\r\n     axis 0 0 90 XYZ\r\n    dof rx\r\n  end\r\n:hierarchy\r\n  begin\r\n    root thigh\r\n    thigh shin\r\n  end\r\n";

    fn amc(frames: &[&str]) -> String {
        let mut s = String::from("#!OML:ASF test\r\n:FULLY-SPECIFIED\r\n:DEGREES\r\n");
        for (i, f) in frames.iter().enumerate() {
            s += &format!("{}\r\n{f}\r\n", i + 1);
        }
        s
    }

    #[test]
    fn forward_kinematics_by_hand() {
        let skel = parse_asf(ASF, "t.asf").unwrap();
        let m = parse_amc(
            &skel,
            &amc(&["root 1 2 3 0 0 0\r\nthigh 0 0 0\r\nshin 0", "root 0 0 0 0 0 90\r\nthigh 0 0 0\r\nshin 90"]),
            "t.amc",
            120.0,
        )
        .unwrap();
        assert_eq!(m.names, ["root", "thigh", "shin", "shin/End"]);
        assert_eq!(m.parents, [None, Some(0), Some(1), Some(2)]);
        assert!((m.frame_time - 1.0 / 120.0).abs() < 1e-12);
        let inch = METRES_PER_INCH;
        let close = |a: Vec3, b: Vec3| norm(sub(a, b)) < 1e-9;
        // Rest: the root at (1, 2, 3) inches, the thigh's end 10 inches below.
        assert!(close(m.positions[0][1], scale([1.0, 2.0, 3.0], inch)));
        assert!(close(m.positions[0][2], scale([1.0, -8.0, 3.0], inch)));
        assert!(close(m.positions[0][3], scale([1.0, -13.0, 3.0], inch)));
        // Frame 2: the root turns 90° about z (-y goes to +x). The shin's rx dof
        // turns about its own axis, which C (90° about z) sets along world y:
        // a rotation about the bone's own direction leaves its end in place.
        assert!(close(m.positions[1][2], scale([10.0, 0.0, 0.0], inch)));
        assert!(close(m.positions[1][3], scale([15.0, 0.0, 0.0], inch)));
    }

    #[test]
    fn dof_axes_follow_the_axis_rotation() {
        // With C = identity, a shin rx of 90° swings its end from -y to -z... as rx rotates about x.
        let asf = ASF.replace("axis 0 0 90 XYZ", "axis 0 0 0 XYZ");
        let skel = parse_asf(&asf, "t.asf").unwrap();
        let m = parse_amc(&skel, &amc(&["root 0 0 0 0 0 0\r\nthigh 0 0 0\r\nshin 90"]), "t.amc", 30.0).unwrap();
        let end = scale(m.positions[0][3], 1.0 / METRES_PER_INCH);
        assert!(norm(sub(end, [0.0, -10.0, -5.0])) < 1e-9, "{end:?}");
    }

    #[test]
    fn malformed_files_name_file_and_line() {
        let skel = parse_asf(ASF, "t.asf").unwrap();
        let cases: &[(&str, &str)] = &[
            ("root 0 0 0 0 0\r\nthigh 0 0 0\r\nshin 0", "t.amc:5: root has 5 values"),
            ("root 0 0 0 0 0 0\r\nthigh 0 x 0\r\nshin 0", "t.amc:6: \"x\" is not a number"),
            ("root 0 0 0 0 0 0\r\nknee 0\r\nshin 0", "t.amc:6: unknown bone \"knee\""),
            ("root 0 0 0 0 0 0\r\nthigh 0 0 0", "t.amc:4: frame without a line for bone shin"),
            ("root 0 0 0 0 0 0\r\nthigh 0 0 0\r\nthigh 0 0 0\r\nshin 0", "t.amc:7: thigh given twice"),
            ("root 0 0 0 0 0 0\r\nthigh 0 0 inf\r\nshin 0", "t.amc:6: \"inf\" is not a number"),
        ];
        for (frame, want) in cases {
            let e = parse_amc(&skel, &amc(&[frame]), "t.amc", 120.0).unwrap_err().to_string();
            assert!(e.starts_with(want), "{e:?} does not start with {want:?}");
        }
        assert!(parse_amc(&skel, ":DEGREES\r\nthigh 0 0 0\r\n", "t.amc", 120.0)
            .unwrap_err()
            .to_string()
            .starts_with("t.amc:2:"));
        assert!(parse_amc(&skel, ":DEGREES\r\n", "t.amc", 120.0).unwrap_err().to_string().contains("no frames"));
        assert!(parse_amc(&skel, &amc(&["root 0 0 0 0 0 0\r\nthigh 0 0 0\r\nshin 0"]), "t.amc", 0.0).is_err());
        for (from, to, want) in [
            (
                "direction 0 -1 0\r\n     length 10",
                "direction 0 -1\r\n     length 10",
                "t.asf:14: direction needs 3 numbers",
            ),
            ("    thigh shin\r\n", "    thigh calf\r\n", "t.asf:33: unknown bone \"calf\""),
            ("axis 0 0 90 XYZ", "axis 0 0 90 XYQ", "t.asf:27: rotation order \"XYQ\""),
            ("  end\r\n  begin\r\n     id 2", "  begin\r\n     id 2", "t.asf:21: 'begin' inside a bone"),
            ("dof rx\r\n", "dof rw\r\n", "t.asf:28: dof \"rw\""),
            ("    root thigh\r\n    thigh shin\r\n", "    root thigh\r\n", "t.asf: bone \"shin\" is not in :hierarchy"),
            (
                "    root thigh\r\n    thigh shin\r\n",
                "    root thigh\r\n    thigh shin\r\n    shin thigh\r\n",
                "t.asf:34: bone \"thigh\" has two parents",
            ),
        ] {
            let e = parse_asf(&ASF.replace(from, to), "t.asf").unwrap_err().to_string();
            assert!(e.starts_with(want), "{e:?} does not start with {want:?}");
        }
        assert!(read_bytes(&[0x1f, 0x8b, 1, 2], b"", 120.0, ("a.asf", "a.amc"))
            .unwrap_err()
            .to_string()
            .starts_with("a.asf: bad gzip"));
    }

    #[test]
    fn truncations_never_panic() {
        let skel = parse_asf(ASF, "t.asf").unwrap();
        let motion = amc(&["root 1 2 3 0 0 0\r\nthigh 0 0 0\r\nshin 0"; 3]);
        for cut in 0..ASF.len() {
            let _ = parse_asf(&ASF[..cut], "t.asf");
        }
        for cut in 0..motion.len() {
            let _ = parse_amc(&skel, &motion[..cut], "t.amc", 120.0);
        }
    }
}
