//! A synthetic stand-in for `../shared/data` (written under cargo's temporary folder): the
//! same folder layout and label files, with one short walk per rig written in
//! each source's format — Bandai Namco BVH (six channels on every joint), CMU
//! BVH on the MotionBuilder and both ASF-derived rigs, CMU and HDM05 ASF/AMC,
//! and the iClone `CC_Base_*` rig with finger and twist bones. No motion
//! capture: the skeleton proportions and the walk are made up here, so the
//! rig, reader and dataset tests run on a clone without the shared data. Nothing
//! of it is committed; the page's end-to-end test opens its iClone file, which the
//! dataset test writes to `target/tmp/page-bvh/`.

use std::path::Path;

type V = [f64; 3];

/// The made-up rest pose (metres, Y up, facing +Z, the left side at +X), by
/// HumanML3D joint name.
fn rest(name: &str) -> V {
    let side = |x: f64| if name.starts_with("right") { -x } else { x };
    let base = name.trim_start_matches("left_").trim_start_matches("right_");
    let [x, y, z] = match base {
        "pelvis" => [0.0, 0.95, 0.0],
        "hip" => [0.09, 0.88, 0.0],
        "knee" => [0.09, 0.46, 0.0],
        "ankle" => [0.09, 0.05, 0.0],
        "foot" => [0.09, 0.01, 0.13],
        "spine1" => [0.0, 1.06, 0.0],
        "spine2" => [0.0, 1.19, 0.0],
        "spine3" => [0.0, 1.25, 0.0],
        "neck" => [0.0, 1.42, 0.0],
        "head" => [0.0, 1.54, 0.0],
        "collar" => [0.07, 1.35, 0.0],
        "shoulder" => [0.18, 1.35, 0.0],
        "elbow" => [0.45, 1.35, 0.0],
        "wrist" => [0.70, 1.35, 0.0],
        other => panic!("no rest position for {other}"),
    };
    [side(x), y, z]
}

fn plus(a: V, b: V) -> V {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

fn minus(a: V, b: V) -> V {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// Which part of the walk a joint's rotation plays.
#[derive(Clone, Copy, PartialEq)]
enum Role {
    Still,
    Hip(f64),
    Knee(f64),
    Shoulder(f64),
}

use Role::*;

/// A joint of a rig: name, parent (an earlier node), rest position (m), role.
struct Node {
    name: String,
    parent: Option<usize>,
    at: V,
    role: Role,
}

struct Rig {
    nodes: Vec<Node>,
}

impl Rig {
    fn new() -> Self {
        Rig { nodes: vec![] }
    }

    fn add(&mut self, name: &str, parent: &str, at: V, role: Role) -> &mut Self {
        let parent = (!parent.is_empty())
            .then(|| self.nodes.iter().position(|n| n.name == parent).unwrap_or_else(|| panic!("no node {parent}")));
        self.nodes.push(Node { name: name.into(), parent, at, role });
        self
    }

    /// `add` at a HumanML3D joint's rest position.
    fn joint(&mut self, name: &str, parent: &str, humanml3d: &str, role: Role) -> &mut Self {
        self.add(name, parent, rest(humanml3d), role)
    }
}

/// The joint's rotation (degrees about X, Y, Z) `t` seconds in.
fn angles(role: Role, t: f64) -> V {
    let s = (std::f64::consts::TAU * 0.9 * t).sin();
    match role {
        Still => [0.0, 0.0, 0.0],
        Hip(sign) => [25.0 * sign * s, 0.0, 0.0],
        Knee(sign) => [30.0 * (sign * s).max(0.0), 0.0, 0.0],
        Shoulder(sign) => [0.0, 15.0 * sign * s, 0.0],
    }
}

/// The root's position `t` seconds in: walking forward at 1 m/s, bobbing.
fn root_at(rest: V, t: f64) -> V {
    plus(rest, [0.0, 0.01 * (std::f64::consts::TAU * 1.8 * t).sin(), 1.0 * t])
}

const LEFT: f64 = 1.0;
const RIGHT: f64 = -1.0;

/// Bandai Namco's rig: a floor root, 21 body joints, `_L` the performer's left.
fn bandai() -> Rig {
    let mut r = Rig::new();
    r.add("joint_Root", "", [0.0; 3], Still).joint("Hips", "joint_Root", "pelvis", Still);
    r.joint("Spine", "Hips", "spine1", Still).joint("Chest", "Spine", "spine2", Still);
    r.joint("Neck", "Chest", "neck", Still).joint("Head", "Neck", "head", Still);
    for (s, side, sign) in [("L", "left", LEFT), ("R", "right", RIGHT)] {
        let n = |b: &str| format!("{b}_{s}");
        let h = |b: &str| format!("{side}_{b}");
        r.joint(&n("Shoulder"), "Chest", &h("collar"), Still);
        r.joint(&n("UpperArm"), &n("Shoulder"), &h("shoulder"), Shoulder(sign));
        r.joint(&n("LowerArm"), &n("UpperArm"), &h("elbow"), Still);
        r.joint(&n("Hand"), &n("LowerArm"), &h("wrist"), Still);
        r.joint(&n("UpperLeg"), "Hips", &h("hip"), Hip(sign));
        r.joint(&n("LowerLeg"), &n("UpperLeg"), &h("knee"), Knee(sign));
        r.joint(&n("Foot"), &n("LowerLeg"), &h("ankle"), Still);
        r.joint(&n("Toes"), &n("Foot"), &h("foot"), Still);
    }
    r
}

/// CMU's MotionBuilder-style rig: no toe joint, the foot's end site is the toe.
fn cmu_motionbuilder() -> Rig {
    let mut r = Rig::new();
    r.joint("hip", "", "pelvis", Still).joint("abdomen", "hip", "spine1", Still);
    r.joint("chest", "abdomen", "spine2", Still).joint("neck", "chest", "neck", Still);
    r.joint("head", "neck", "head", Still);
    for (s, side, sign) in [("l", "left", LEFT), ("r", "right", RIGHT)] {
        let n = |b: &str| format!("{s}{b}");
        let h = |b: &str| format!("{side}_{b}");
        r.joint(&n("Collar"), "chest", &h("collar"), Still);
        r.joint(&n("Shldr"), &n("Collar"), &h("shoulder"), Shoulder(sign));
        r.joint(&n("ForeArm"), &n("Shldr"), &h("elbow"), Still);
        r.joint(&n("Hand"), &n("ForeArm"), &h("wrist"), Still);
        r.joint(&n("Thigh"), "hip", &h("hip"), Hip(sign));
        r.joint(&n("Shin"), &n("Thigh"), &h("knee"), Knee(sign));
        r.joint(&n("Foot"), &n("Shin"), &h("ankle"), Still);
        r.joint(&format!("{}/End", n("Foot")), &n("Foot"), &h("foot"), Still);
    }
    r
}

/// The ASF skeleton as BVH: each bone a node at its start, clavicles from the
/// thorax. `names` gives the file's name for each ASF bone.
fn cmu_asf(names: &dyn Fn(&str) -> String) -> Rig {
    let mut r = Rig::new();
    let n = |b: &str| names(b);
    r.joint(&n("hip"), "", "pelvis", Still);
    r.joint(&n("lowerback"), &n("hip"), "pelvis", Still);
    r.joint(&n("upperback"), &n("lowerback"), "spine1", Still);
    r.joint(&n("thorax"), &n("upperback"), "spine3", Still);
    r.add(&n("lowerneck"), &n("thorax"), [0.0, 1.36, 0.0], Still);
    r.add(&n("upperneck"), &n("lowerneck"), [0.0, 1.45, 0.0], Still);
    r.joint(&n("head"), &n("upperneck"), "head", Still);
    for (s, side, sign) in [("l", "left", LEFT), ("r", "right", RIGHT)] {
        let b = |x: &str| n(&format!("{s}{x}"));
        let h = |x: &str| format!("{side}_{x}");
        r.add(&b("clavicle"), &n("thorax"), [0.0, 1.36, 0.0], Still);
        r.joint(&b("humerus"), &b("clavicle"), &h("shoulder"), Shoulder(sign));
        r.joint(&b("radius"), &b("humerus"), &h("elbow"), Still);
        r.joint(&b("wrist"), &b("radius"), &h("wrist"), Still);
        r.joint(&b("hipjoint"), &n("hip"), "pelvis", Still);
        r.joint(&b("femur"), &b("hipjoint"), &h("hip"), Hip(sign));
        r.joint(&b("tibia"), &b("femur"), &h("knee"), Knee(sign));
        r.joint(&b("foot"), &b("tibia"), &h("ankle"), Still);
        r.joint(&b("toes"), &b("foot"), &h("foot"), Still);
    }
    r
}

/// The joint names of later CMU conversions of the ASF skeleton.
fn asf_named(bone: &str) -> String {
    let side = |b: &str| match bone.as_bytes()[0] {
        b'l' => format!("Left{b}"),
        _ => format!("Right{b}"),
    };
    match bone {
        "hip" => "Hips".into(),
        "lowerback" => "LowerBack".into(),
        "upperback" => "Spine".into(),
        "thorax" => "Spine1".into(),
        "lowerneck" => "Neck".into(),
        "upperneck" => "Neck1".into(),
        "head" => "Head".into(),
        "lhipjoint" => "LHipJoint".into(),
        "rhipjoint" => "RHipJoint".into(),
        _ => side(match &bone[1..] {
            "clavicle" => "Shoulder",
            "humerus" => "Arm",
            "radius" => "ForeArm",
            "wrist" => "Hand",
            "femur" => "UpLeg",
            "tibia" => "Leg",
            "foot" => "Foot",
            "toes" => "ToeBase",
            other => panic!("no name for {other}"),
        }),
    }
}

/// Reallusion's Character Creator rig with a twist and a finger bone per arm
/// (which the mapping must ignore).
fn cc_base() -> Rig {
    let mut r = Rig::new();
    r.add("CC_Base_BoneRoot", "", [0.0; 3], Still).joint("CC_Base_Hip", "CC_Base_BoneRoot", "pelvis", Still);
    r.add("CC_Base_Pelvis", "CC_Base_Hip", [0.0, 0.93, 0.0], Still);
    r.joint("CC_Base_Waist", "CC_Base_Hip", "spine1", Still);
    r.joint("CC_Base_Spine01", "CC_Base_Waist", "spine2", Still);
    r.joint("CC_Base_Spine02", "CC_Base_Spine01", "spine3", Still);
    r.joint("CC_Base_NeckTwist01", "CC_Base_Spine02", "neck", Still);
    r.add("CC_Base_NeckTwist02", "CC_Base_NeckTwist01", [0.0, 1.47, 0.0], Still);
    r.joint("CC_Base_Head", "CC_Base_NeckTwist02", "head", Still);
    for (s, side, sign) in [("L", "left", LEFT), ("R", "right", RIGHT)] {
        let n = |b: &str| format!("CC_Base_{s}_{b}");
        let h = |b: &str| format!("{side}_{b}");
        r.joint(&n("Clavicle"), "CC_Base_Spine02", &h("collar"), Still);
        r.joint(&n("Upperarm"), &n("Clavicle"), &h("shoulder"), Shoulder(sign));
        r.add(&n("UpperarmTwist01"), &n("Upperarm"), [sign * 0.3, 1.35, 0.0], Still);
        r.joint(&n("Forearm"), &n("Upperarm"), &h("elbow"), Still);
        r.joint(&n("Hand"), &n("Forearm"), &h("wrist"), Still);
        r.add(&n("Index1"), &n("Hand"), [sign * 0.79, 1.35, 0.02], Still);
        r.joint(&n("Thigh"), "CC_Base_Pelvis", &h("hip"), Hip(sign));
        r.joint(&n("Calf"), &n("Thigh"), &h("knee"), Knee(sign));
        r.joint(&n("Foot"), &n("Calf"), &h("ankle"), Still);
        r.joint(&n("ToeBase"), &n("Foot"), &h("foot"), Still);
    }
    r
}

impl Rig {
    fn children(&self, i: usize) -> Vec<usize> {
        (0..self.nodes.len()).filter(|&k| self.nodes[k].parent == Some(i)).collect()
    }

    /// Node `i`'s rest offset from its parent, in metres.
    fn offset(&self, i: usize) -> V {
        let n = &self.nodes[i];
        n.parent.map_or(n.at, |p| minus(n.at, self.nodes[p].at))
    }

    /// The HIERARCHY text of node `i` and below; `order` collects the joints
    /// in file order, which is also the order of the frame values.
    fn hierarchy(&self, i: usize, depth: usize, f: &BvhFormat, out: &mut String, order: &mut Vec<usize>) {
        let pad = "  ".repeat(depth);
        let n = &self.nodes[i];
        let o = self.offset(i).map(|v| format!("{:.4}", v * f.units)).join(" ");
        if let Some(parent) = n.name.strip_suffix("/End") {
            assert_eq!(self.nodes[n.parent.unwrap()].name, parent);
            out.push_str(&format!("{pad}End Site\n{pad}{{\n{pad}  OFFSET {o}\n{pad}}}\n"));
            return;
        }
        let kind = if n.parent.is_none() { "ROOT" } else { "JOINT" };
        out.push_str(&format!("{pad}{kind} {}\n{pad}{{\n{pad}  OFFSET {o}\n", n.name));
        let channels = if n.parent.is_none() || f.six {
            "CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation"
        } else {
            "CHANNELS 3 Zrotation Xrotation Yrotation"
        };
        out.push_str(&format!("{pad}  {channels}\n"));
        order.push(i);
        let kids = self.children(i);
        if kids.is_empty() {
            out.push_str(&format!(
                "{pad}  End Site\n{pad}  {{\n{pad}    OFFSET 0 {:.4} 0\n{pad}  }}\n",
                0.05 * f.units
            ));
        }
        for k in kids {
            self.hierarchy(k, depth + 1, f, out, order);
        }
        out.push_str(&format!("{pad}}}\n"));
    }
}

/// How a source writes its BVH files.
struct BvhFormat {
    /// File units per metre.
    units: f64,
    fps: f64,
    /// Position channels on every joint (as Bandai Namco's files have).
    six: bool,
}

/// A BVH of `rig` walking for `seconds`.
fn bvh(rig: &Rig, f: &BvhFormat, seconds: f64) -> String {
    let (mut out, mut order) = (String::from("HIERARCHY\n"), vec![]);
    rig.hierarchy(0, 0, f, &mut out, &mut order);
    let frames = (seconds * f.fps).round() as usize;
    out.push_str(&format!("MOTION\nFrames: {frames}\nFrame Time: {:.6}\n", 1.0 / f.fps));
    for k in 0..frames {
        let t = k as f64 / f.fps;
        let mut row: Vec<String> = vec![];
        for &i in &order {
            let n = &rig.nodes[i];
            if n.parent.is_none() || f.six {
                let p = if n.parent.is_none() { root_at(n.at, t) } else { rig.offset(i) };
                row.extend(p.iter().map(|v| format!("{:.3}", v * f.units)));
            }
            let [x, y, z] = angles(n.role, t);
            row.extend([z, x, y].iter().map(|v| format!("{v:.2}")));
        }
        out.push_str(&row.join(" "));
        out.push('\n');
    }
    out
}

/// Metres per ASF length unit at `:units length 0.45` (inches / 0.45).
const ASF_UNIT: f64 = 0.0254 / 0.45;

/// The ASF skeleton and an AMC walk: bones from start to end, each rotating
/// itself; `rig` is [`cmu_asf`] with CMU's own bone names.
fn asf_amc(fps: f64, seconds: f64) -> (String, String) {
    let rig = cmu_asf(&|b| b.to_string());
    // A bone per non-root node, from the node to its first child (a leaf: 4 cm on).
    let mut bones = String::new();
    let mut hierarchy = vec![];
    for (i, n) in rig.nodes.iter().enumerate().skip(1) {
        let end = rig.children(i).first().map_or(plus(n.at, [0.0, 0.0, 0.04]), |&c| rig.nodes[c].at);
        let d = minus(end, n.at);
        let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        bones.push_str(&format!(
            "  begin\n     id {i}\n     name {}\n     direction {:.6} {:.6} {:.6}\n     length {:.4}\n     axis 0 0 0  XYZ\n    dof rx ry rz\n  end\n",
            n.name,
            d[0] / len,
            d[1] / len,
            d[2] / len,
            len / ASF_UNIT
        ));
    }
    // Children of a bone start at its end: a node's children hang from the bone that ends there.
    for (i, n) in rig.nodes.iter().enumerate() {
        let kids: Vec<&str> = rig.children(i).iter().map(|&k| rig.nodes[k].name.as_str()).collect();
        if kids.is_empty() {
            continue;
        }
        // Every child starts at the same point, where this bone ends.
        assert!(rig.children(i).iter().all(|&k| rig.nodes[k].at == rig.nodes[rig.children(i)[0]].at), "{}", n.name);
        let name = if i == 0 { "root" } else { n.name.as_str() };
        hierarchy.push(format!("{name} {}", kids.join(" ")));
    }
    let asf = format!(
        "# A made-up skeleton for the repository's tests (not motion capture).\n:version 1.10\n:name FIXTURE\n:units\n  mass 1.0\n  length 0.45\n  angle deg\n:documentation\n  Written by tests/common/mocap_tree.rs.\n:root\n   order TX TY TZ RX RY RZ\n   axis XYZ\n   position 0 0 0\n   orientation 0 0 0\n:bonedata\n{bones}:hierarchy\n  begin\n{}\n  end\n",
        hierarchy.iter().map(|h| format!("    {h}")).collect::<Vec<_>>().join("\n")
    );
    let mut amc = String::from("# A made-up walk for the repository's tests.\n:FULLY-SPECIFIED\n:DEGREES\n");
    let frames = (seconds * fps).round() as usize;
    for f in 0..frames {
        let t = f as f64 / fps;
        let r = root_at(rig.nodes[0].at, t);
        amc.push_str(&format!(
            "{}\nroot {:.4} {:.4} {:.4} 0 0 0\n",
            f + 1,
            r[0] / ASF_UNIT,
            r[1] / ASF_UNIT,
            r[2] / ASF_UNIT
        ));
        for n in rig.nodes.iter().skip(1) {
            let [x, y, z] = angles(n.role, t);
            amc.push_str(&format!("{} {x:.2} {y:.2} {z:.2}\n", n.name));
        }
    }
    (asf, amc)
}

fn gz(text: &str) -> Vec<u8> {
    use std::io::Write;
    let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::best());
    e.write_all(text.as_bytes()).unwrap();
    e.finish().unwrap()
}

/// Every file of the tree, by path relative to its root.
pub fn files() -> Vec<(String, Vec<u8>)> {
    let mut out: Vec<(String, Vec<u8>)> = vec![];
    let mut text = |p: &str, t: &str| out.push((p.to_string(), t.as_bytes().to_vec()));
    text(
        "README.md",
        "A synthetic stand-in for the shared motion capture, written by tests/common/mocap_tree.rs:\n\
         the same layout and label files, one made-up walk per rig. Not motion capture.\n",
    );
    for (d, contents, styles) in [
        ("dataset-1", ["walk", "bow"], ["normal", "old"]),
        ("dataset-2", ["walk", "wave-left-hand"], ["normal", "elderly"]),
    ] {
        let lines = |v: [&str; 2]| v.iter().map(|c| format!("{d}_{c}\n")).collect::<String>();
        text(&format!("bandai-namco/{d}/content_label.txt"), &lines(contents));
        text(&format!("bandai-namco/{d}/style_label.txt"), &lines(styles));
    }
    let mut bin = |p: &str, b: Vec<u8>| out.push((p.to_string(), b));
    let walk = |rig: &Rig, units: f64, six: bool| gz(&bvh(rig, &BvhFormat { units, fps: 30.0, six }, 3.0));
    // Take numbers 9xx: no file of the shared data has them, so none is mistaken for one.
    for (d, take, content, style) in [
        ("dataset-1", "walk_normal_901", 0, 0),
        ("dataset-1", "bow_old_901", 1, 1),
        ("dataset-2", "walk_normal_901", 0, 0),
        ("dataset-2", "wave-left-hand_elderly_901", 1, 1),
    ] {
        let base = format!("bandai-namco/{d}/data/{d}_{take}");
        bin(&format!("{base}.bvh.gz"), walk(&bandai(), 100.0, true));
        bin(&format!("{base}.json"), format!("{{\"content\": {content}, \"style\": {style}}}").into_bytes());
    }
    bin("cmu/bvh/90_01.bvh.gz", walk(&cmu_motionbuilder(), 100.0, false));
    bin("cmu/bvh/90_02.bvh.gz", walk(&cmu_asf(&|b| b.to_string()), 1.0 / ASF_UNIT, false));
    bin("cmu/bvh/90_03.bvh.gz", walk(&cmu_asf(&asf_named), 1.0 / ASF_UNIT, false));
    bin("cmu/iclone-bvh/92_91.bvh.gz", walk(&cc_base(), 100.0, false));
    let (asf, amc) = asf_amc(30.0, 3.0);
    bin("cmu/amc/91.asf", asf.clone().into_bytes());
    bin("cmu/amc/91_01.amc.gz", gz(&amc));
    bin("hdm05/HDM_fx.asf", asf.into_bytes());
    let (_, short) = asf_amc(30.0, 1.2);
    bin("hdm05/HDM_fx_squat1Reps_001_30.amc.gz", gz(&short));
    bin("hdm05/HDM_fx_kickLFront1Reps_001_30.amc.gz", gz(&amc));
    let header = "take\tframerate\tcmu_description\tkit_ml_sentences\n";
    let mut text = |p: &str, t: String| out.push((p.to_string(), t.into_bytes()));
    text(
        "cmu/takes.tsv",
        format!(
            "{header}90_01\t30\twalk\tA person walks forward. | Someone takes a few steps ahead.\n\
             90_02\t30\twalk\t\n90_03\t30\tbrisk walk\tA man walks straight ahead.\n"
        ),
    );
    text("cmu/amc/takes.tsv", format!("{header}91_01\t30\twalk\tThe person walks forward slowly.\n"));
    text("cmu/iclone-bvh/takes.tsv", format!("{header}92_91\t30\tslow walk\t\n"));
    text(
        "hdm05/clips.tsv",
        "clip\tactor\tclass\tframerate\nHDM_fx_squat1Reps_001_30\tfx\tsquat1Reps\t30\n\
         HDM_fx_kickLFront1Reps_001_30\tfx\tkickLFront1Reps\t30\n"
            .to_string(),
    );
    out.sort();
    out
}

/// The tree, written once per test process under cargo's temporary folder (nothing of
/// it is committed: its Bandai Namco part has the shared data's layout and names).
pub fn dir() -> std::path::PathBuf {
    static DIR: std::sync::OnceLock<std::path::PathBuf> = std::sync::OnceLock::new();
    DIR.get_or_init(|| {
        let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("mocap-tree-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        write(&d);
        d
    })
    .clone()
}

/// The tree's file that the page's end-to-end test opens as a user's BVH, and where the
/// dataset test writes it for that test (under the target folder, not committed).
pub const PAGE_BVH: (&str, &str) = ("cmu/iclone-bvh/92_91.bvh.gz", "page-bvh/cc-base-walk.bvh.gz");

/// Writes the tree into `root`.
pub fn write(root: &Path) {
    for (rel, bytes) in files() {
        let p = root.join(rel);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, bytes).unwrap();
    }
}
