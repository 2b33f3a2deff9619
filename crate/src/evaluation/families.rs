//! Action families and their physical checks: does a motion do what a family of
//! prompts asks (walk backwards, squat, kick, lie down...)? Each family of
//! `crate/data/families.toml` names the dataset labels of its real clips, prompts
//! phrased unlike any training caption, and checks on measures computed from the
//! joints. The same checks score real clips (how often the data itself passes)
//! and generated motions.

use crate::motion::quat::*;
use crate::motion::Pose;
use serde::{Deserialize, Serialize};

/// The family set shipped with the crate.
pub const BUILTIN_FAMILIES: &str = include_str!("../../data/families.toml");

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum FamilyError {
    #[error("families: {0}")]
    Parse(String),
    #[error("families: {0}")]
    Invalid(String),
}

/// Measures of one motion (`[frame][joint]`, HumanML3D joints, metres, y up, the floor
/// at y = 0, 20 fps). Directions are relative to the first frame's facing; left is positive.
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq)]
pub struct Measures {
    /// Root displacement first to last frame along the first frame's facing (m; backwards < 0).
    pub forward: f64,
    /// The same to the performer's left (m; right < 0).
    pub sideways: f64,
    /// Horizontal root path length (m).
    pub path: f64,
    /// Heading change first to last frame, unwrapped (degrees; left turns > 0).
    pub turn: f64,
    /// Largest heading change from the first frame at any frame (degrees, absolute).
    pub max_turn: f64,
    /// Lowest head height (m).
    pub head_min: f64,
    /// First frame's head height minus the lowest (m).
    pub head_drop: f64,
    /// Lowest pelvis height (m).
    pub pelvis_min: f64,
    /// Highest point of the left / right foot joints (ankle, toe) above the floor (m).
    pub left_foot_max: f64,
    pub right_foot_max: f64,
    /// Highest frame-wise minimum of all four foot joints: both feet off the floor (m).
    pub both_feet_air: f64,
    /// Highest left / right wrist above the head (m; below < 0).
    pub left_wrist_over_head: f64,
    pub right_wrist_over_head: f64,
    /// Highest wrist above the pelvis (m).
    pub wrist_over_pelvis: f64,
    /// Mean speed of each wrist relative to the pelvis (m/s).
    pub left_wrist_speed: f64,
    pub right_wrist_speed: f64,
    /// Lowest wrist height (m): reaching to the floor.
    pub wrist_min: f64,
    /// Largest forward lean of the pelvis-to-neck line from vertical (degrees).
    pub lean: f64,
    /// Mean horizontal root speed (m/s).
    pub speed: f64,
}

const HEAD: usize = 15;
const NECK: usize = 12;
const PELVIS: usize = 0;
const L_WRIST: usize = 20;
const R_WRIST: usize = 21;
const L_FEET: [usize; 2] = [7, 10];
const R_FEET: [usize; 2] = [8, 11];

fn heading(p: &Pose) -> f64 {
    // Right minus left of hips and shoulders, as `canonicalize`; forward = up × across.
    let across = add(sub(p[2], p[1]), sub(p[17], p[16]));
    let fwd = cross([0.0, 1.0, 0.0], across);
    fwd[0].atan2(fwd[2])
}

fn max(it: impl Iterator<Item = f64>) -> f64 {
    it.fold(f64::NEG_INFINITY, f64::max)
}
fn min(it: impl Iterator<Item = f64>) -> f64 {
    it.fold(f64::INFINITY, f64::min)
}

/// The measures of one motion; `fps` is its frame rate. Needs at least 2 frames.
pub fn measures(joints: &[Pose], fps: f64) -> Measures {
    let n = joints.len();
    if n < 2 {
        return Measures::default();
    }
    let (first, last) = (&joints[0], &joints[n - 1]);
    let headings: Vec<f64> = joints.iter().map(heading).collect();
    let h0 = headings[0];
    let (fwd, left) = ([h0.sin(), 0.0, h0.cos()], [h0.cos(), 0.0, -h0.sin()]);
    let d = sub(last[PELVIS], first[PELVIS]);
    // Unwrapped heading relative to the first frame.
    let (mut acc, mut prev, mut max_turn) = (0.0f64, h0, 0.0f64);
    for &h in &headings[1..] {
        let mut dh = h - prev;
        while dh > std::f64::consts::PI {
            dh -= 2.0 * std::f64::consts::PI;
        }
        while dh < -std::f64::consts::PI {
            dh += 2.0 * std::f64::consts::PI;
        }
        acc += dh;
        prev = h;
        max_turn = max_turn.max(acc.abs());
    }
    let horiz = |a: Vec3, b: Vec3| ((a[0] - b[0]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
    let path: f64 = joints.windows(2).map(|w| horiz(w[1][PELVIS], w[0][PELVIS])).sum();
    let secs = (n - 1) as f64 / fps;
    let wrist_speed = |j: usize| {
        joints.windows(2).map(|w| norm(sub(sub(w[1][j], w[1][PELVIS]), sub(w[0][j], w[0][PELVIS])))).sum::<f64>() / secs
    };
    let head_min = min(joints.iter().map(|p| p[HEAD][1]));
    Measures {
        forward: dot(d, fwd),
        sideways: dot(d, left),
        path,
        turn: acc.to_degrees(),
        max_turn: max_turn.to_degrees(),
        head_min,
        head_drop: first[HEAD][1] - head_min,
        pelvis_min: min(joints.iter().map(|p| p[PELVIS][1])),
        left_foot_max: max(joints.iter().flat_map(|p| L_FEET.map(|j| p[j][1]))),
        right_foot_max: max(joints.iter().flat_map(|p| R_FEET.map(|j| p[j][1]))),
        both_feet_air: max(joints.iter().map(|p| min(L_FEET.iter().chain(&R_FEET).map(|&j| p[j][1])))),
        left_wrist_over_head: max(joints.iter().map(|p| p[L_WRIST][1] - p[HEAD][1])),
        right_wrist_over_head: max(joints.iter().map(|p| p[R_WRIST][1] - p[HEAD][1])),
        wrist_over_pelvis: max(joints.iter().map(|p| p[L_WRIST][1].max(p[R_WRIST][1]) - p[PELVIS][1])),
        left_wrist_speed: wrist_speed(L_WRIST),
        right_wrist_speed: wrist_speed(R_WRIST),
        wrist_min: min(joints.iter().map(|p| p[L_WRIST][1].min(p[R_WRIST][1]))),
        lean: max(joints.iter().zip(&headings).map(|(p, h)| {
            let s = sub(p[NECK], p[PELVIS]);
            dot(s, [h.sin(), 0.0, h.cos()]).atan2(s[1]).to_degrees()
        })),
        speed: path / secs,
    }
}

impl Measures {
    /// A measure by its name in the families file.
    pub fn get(&self, name: &str) -> Option<f64> {
        Some(match name {
            "forward" => self.forward,
            "backward" => -self.forward,
            "sideways" => self.sideways,
            "sideways_abs" => self.sideways.abs(),
            "path" => self.path,
            "turn" => self.turn,
            "turn_abs" => self.turn.abs(),
            "max_turn" => self.max_turn,
            "head_min" => self.head_min,
            "head_drop" => self.head_drop,
            "pelvis_min" => self.pelvis_min,
            "left_foot_max" => self.left_foot_max,
            "right_foot_max" => self.right_foot_max,
            "foot_max" => self.left_foot_max.max(self.right_foot_max),
            "both_feet_air" => self.both_feet_air,
            "left_wrist_over_head" => self.left_wrist_over_head,
            "right_wrist_over_head" => self.right_wrist_over_head,
            "wrist_over_head" => self.left_wrist_over_head.max(self.right_wrist_over_head),
            "both_wrists_over_head" => self.left_wrist_over_head.min(self.right_wrist_over_head),
            "wrist_over_pelvis" => self.wrist_over_pelvis,
            "left_wrist_speed" => self.left_wrist_speed,
            "right_wrist_speed" => self.right_wrist_speed,
            "wrist_speed" => self.left_wrist_speed.max(self.right_wrist_speed),
            "wrist_min" => self.wrist_min,
            "lean" => self.lean,
            "speed" => self.speed,
            _ => return None,
        })
    }
}

/// One check: the named measure lies within [min, max].
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Check {
    pub measure: String,
    #[serde(default)]
    pub min: Option<f64>,
    #[serde(default)]
    pub max: Option<f64>,
}

impl Check {
    pub fn passes(&self, m: &Measures) -> bool {
        let v = m.get(&self.measure).unwrap_or(f64::NAN);
        self.min.is_none_or(|lo| v >= lo) && self.max.is_none_or(|hi| v <= hi)
    }
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Family {
    pub name: String,
    /// Dataset content labels whose clips belong to the family.
    #[serde(default)]
    pub labels: Vec<String>,
    /// Take-name prefixes of clips that belong to it (for labels that mix actions).
    #[serde(default)]
    pub takes: Vec<String>,
    pub prompts: Vec<String>,
    pub checks: Vec<Check>,
}

impl Family {
    /// Whether a dataset clip (name, content label) belongs to the family; a mirrored
    /// clip `M<name>` belongs where its label does.
    pub fn contains(&self, clip: &str, label: &str) -> bool {
        // No source's take name starts with "M", so a leading "M" is the mirror's.
        let take = clip.strip_prefix('M').unwrap_or(clip);
        self.labels.iter().any(|l| l == label) || self.takes.iter().any(|t| take.starts_with(t.as_str()))
    }
    pub fn passes(&self, m: &Measures) -> bool {
        self.checks.iter().all(|c| c.passes(m))
    }
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct FamilyFile {
    family: Vec<Family>,
}

/// Parse and check a families file: known measures, at least 5 prompts, a bound per check.
pub fn parse_families(text: &str) -> Result<Vec<Family>, FamilyError> {
    let f: FamilyFile = toml::from_str(text).map_err(|e| FamilyError::Parse(e.to_string()))?;
    let probe = Measures::default();
    for fam in &f.family {
        let bad = |m: String| Err(FamilyError::Invalid(format!("family {:?}: {m}", fam.name)));
        if fam.prompts.len() < 5 {
            return bad(format!("{} prompts, at least 5 are needed", fam.prompts.len()));
        }
        if fam.checks.is_empty() {
            return bad("no checks".into());
        }
        for c in &fam.checks {
            if probe.get(&c.measure).is_none() {
                return bad(format!("unknown measure {:?}", c.measure));
            }
            if c.min.is_none() && c.max.is_none() {
                return bad(format!("check on {:?} has neither min nor max", c.measure));
            }
        }
    }
    Ok(f.family)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A standing figure at the origin facing +Z (left at +X), head 1.6 m up.
    fn stand() -> Pose {
        let mut p = vec![[0.0, 1.0, 0.0]; 22];
        for (j, x) in [(1, 0.1), (2, -0.1), (16, 0.2), (17, -0.2), (20, 0.25), (21, -0.25), (18, 0.22), (19, -0.22)] {
            p[j][0] = x;
        }
        for j in [16, 17, 12] {
            p[j][1] = 1.45;
        }
        p[15][1] = 1.6;
        p[20][1] = 0.85;
        p[21][1] = 0.85;
        for j in [7, 8] {
            p[j][1] = 0.08;
        }
        for j in [10, 11] {
            p[j][1] = 0.02;
        }
        p[7][0] = 0.1;
        p[10][0] = 0.1;
        p[8][0] = -0.1;
        p[11][0] = -0.1;
        p
    }

    fn moved(p: &Pose, d: Vec3) -> Pose {
        p.iter().map(|&v| add(v, d)).collect()
    }

    fn turned(p: &Pose, deg: f64) -> Pose {
        let q = qyaw(deg.to_radians());
        p.iter().map(|&v| qrot(q, v)).collect()
    }

    #[test]
    fn walking_backwards_turning_and_raising() {
        let s = stand();
        let back: Vec<Pose> = (0..41).map(|t| moved(&s, [0.0, 0.0, -0.05 * t as f64])).collect();
        let m = measures(&back, 20.0);
        assert!((m.forward + 2.0).abs() < 1e-9 && m.sideways.abs() < 1e-9 && (m.speed - 1.0).abs() < 1e-9, "{m:?}");
        assert_eq!(m.get("backward"), Some(2.0));
        // Turning on the spot by +90° about y.
        let turn: Vec<Pose> = (0..19).map(|t| turned(&s, 5.0 * t as f64)).collect();
        let m = measures(&turn, 20.0);
        let left_is_positive = qrot(qyaw(90f64.to_radians()), [0.0, 0.0, 1.0])[0] > 0.0;
        assert!((m.turn.abs() - 90.0).abs() < 1e-6 && (m.turn > 0.0) == left_is_positive, "{m:?}");
        // The right hand over the head.
        let mut up = s.clone();
        up[21][1] = 1.9;
        let m = measures(&[s.clone(), up], 20.0);
        assert!((m.right_wrist_over_head - 0.3).abs() < 1e-9 && m.left_wrist_over_head < 0.0);
        assert!(m.head_drop.abs() < 1e-9 && m.lean.abs() < 1e-6);
        // A hop: every foot joint 0.2 m up in one frame.
        let hop: Vec<Pose> = vec![s.clone(), moved(&s, [0.0, 0.2, 0.0]), s.clone()];
        assert!((measures(&hop, 20.0).both_feet_air - 0.22).abs() < 1e-9);
    }

    #[test]
    fn standing_still_passes_no_family() {
        let still: Vec<Pose> = (0..120).map(|_| stand()).collect();
        let m = measures(&still, 20.0);
        for f in parse_families(BUILTIN_FAMILIES).unwrap() {
            assert!(!f.passes(&m), "standing still passes {:?}: {m:?}", f.name);
        }
    }

    #[test]
    fn prompts_are_not_training_captions() {
        use crate::data::captions::{CaptionParts, Label};
        let parts = CaptionParts::builtin();
        let mut captions = std::collections::HashSet::new();
        for seed in 0..30 {
            for content in parts.bandai_contents() {
                captions.extend(parts.captions_for(&Label::Bandai { content, style: "normal" }, seed).unwrap());
            }
            for class in parts.hdm05_classes() {
                captions.extend(parts.captions_for(&Label::Hdm05 { class }, seed).unwrap());
            }
        }
        let norm = |s: &str| s.trim().trim_end_matches('.').to_lowercase();
        let captions: std::collections::HashSet<String> = captions.iter().map(|c| norm(c)).collect();
        for f in parse_families(BUILTIN_FAMILIES).unwrap() {
            for p in &f.prompts {
                assert!(!captions.contains(&norm(p)), "{:?}: {p:?} is a training caption", f.name);
            }
        }
    }

    #[test]
    fn the_shipped_families_parse() {
        let f = parse_families(BUILTIN_FAMILIES).unwrap();
        assert!(f.len() >= 22, "{}", f.len());
        for name in ["walk", "walk backwards", "squat", "kick", "lie down", "jump", "dance", "sit down"] {
            assert!(f.iter().any(|x| x.name == name), "{name}");
        }
        let ok = "[[family]]\nname = \"x\"\nprompts = [\"a\", \"b\", \"c\", \"d\", \"e\"]\nchecks = [{ measure = \"forward\", min = 1.0 }]\n";
        assert!(parse_families(ok).is_ok());
        for (from, to, want) in [
            ("\"forward\"", "\"forwards\"", "unknown measure"),
            (", min = 1.0", "", "neither min nor max"),
            ("\"e\"", "", "4 prompts"),
            ("checks", "check", "unknown field"),
        ] {
            let e = parse_families(&ok.replace(from, to)).unwrap_err().to_string();
            assert!(e.contains(want), "{e}");
        }
    }
}
