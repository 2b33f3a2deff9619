//! The cases of the edit metrics (`salad eval-edits`, `crate/data/edit_cases.toml`)
//! and the measures that are not distances: whether a mirrored edit raised the
//! other hand, and how far an edit moved toward its target text.

use crate::pipeline::{Edit, Keep};
use serde::Deserialize;

/// The shipped cases.
pub const BUILTIN_EDIT_CASES: &str = include_str!("../../data/edit_cases.toml");

/// HumanML3D's wrist joints.
pub const LEFT_WRIST: usize = 20;
pub const RIGHT_WRIST: usize = 21;

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum EditCaseError {
    #[error("edit cases: {0}")]
    Parse(String),
    #[error("edit case {name:?}: {message}")]
    Invalid { name: String, message: String },
}

/// What a case does to its source.
#[derive(Debug, Clone, PartialEq)]
pub enum CaseEdit {
    /// One of the paper's attention edits; for mirroring, the wrist the source raises.
    Attention { edit: Edit, raised: Option<usize> },
    /// Keep these of the source, regenerate the rest under the target.
    Inpaint(Keep),
}

/// A source prompt, its edit, and the text the edit should move toward.
#[derive(Debug, Clone, PartialEq)]
pub struct EditCase {
    pub name: String,
    pub prompt: String,
    pub target: String,
    pub edit: CaseEdit,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCase {
    name: String,
    kind: String,
    prompt: String,
    target: Option<String>,
    source_fraction: Option<f64>,
    word: Option<String>,
    scale: Option<f64>,
    mode: Option<String>,
    raised: Option<String>,
    keep_parts: Option<Vec<String>>,
    keep_frames: Option<Vec<[usize; 2]>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CaseFile {
    case: Vec<RawCase>,
}

/// The cases of an edit-cases file, each checked for what its kind needs.
pub fn parse_edit_cases(text: &str) -> Result<Vec<EditCase>, EditCaseError> {
    let f: CaseFile = toml::from_str(text).map_err(|e| EditCaseError::Parse(e.to_string()))?;
    f.case.into_iter().map(check).collect()
}

fn check(c: RawCase) -> Result<EditCase, EditCaseError> {
    let bad = |message: String| EditCaseError::Invalid { name: c.name.clone(), message };
    let need = |v: &Option<String>, what: &str| v.clone().ok_or_else(|| bad(format!("kind {} needs {what}", c.kind)));
    let target = match c.kind.as_str() {
        "reweight" => c.target.clone().unwrap_or_else(|| c.prompt.clone()),
        _ => need(&c.target, "a target")?,
    };
    let edit = match c.kind.as_str() {
        "word_swap" => CaseEdit::Attention {
            edit: Edit::WordSwap {
                target: target.clone(),
                source_fraction: c.source_fraction.unwrap_or(crate::pipeline::DEFAULT_SOURCE_FRACTION),
            },
            raised: None,
        },
        "refine" => CaseEdit::Attention { edit: Edit::Refine { target: target.clone() }, raised: None },
        "reweight" => CaseEdit::Attention {
            edit: Edit::Reweight {
                word: need(&c.word, "a word")?,
                scale: c.scale.ok_or_else(|| bad("kind reweight needs a scale".into()))?,
            },
            raised: None,
        },
        "mirror" => {
            let raised = match c.raised.as_deref() {
                None => None,
                Some("right") => Some(RIGHT_WRIST),
                Some("left") => Some(LEFT_WRIST),
                Some(other) => return Err(bad(format!("raised must be right or left, got {other:?}"))),
            };
            CaseEdit::Attention { edit: Edit::Mirror { mode: need(&c.mode, "a mode")? }, raised }
        }
        "inpaint" => {
            let keep = Keep {
                frames: c.keep_frames.clone().unwrap_or_default(),
                parts: c.keep_parts.clone().unwrap_or_default(),
                ..Keep::default()
            };
            if keep.frames.is_empty() && keep.parts.is_empty() {
                return Err(bad("kind inpaint needs keep_parts or keep_frames".into()));
            }
            CaseEdit::Inpaint(keep)
        }
        other => {
            return Err(bad(format!("unknown kind {other:?}; kinds are word_swap, refine, reweight, mirror, inpaint")))
        }
    };
    Ok(EditCase { name: c.name, prompt: c.prompt, target, edit })
}

/// The highest point (y, m) a joint reaches.
fn top(joints: &[Vec<[f64; 3]>], j: usize) -> f64 {
    joints.iter().map(|p| p[j][1]).fold(f64::NEG_INFINITY, f64::max)
}

/// Whether a mirrored edit raised the other hand: in the edit, the other wrist
/// peaks above the `first` one and at least 0.3 m above where it peaked in
/// the source.
pub fn raised_other_hand(source: &[Vec<[f64; 3]>], edit: &[Vec<[f64; 3]>], first: usize) -> bool {
    let other = if first == RIGHT_WRIST { LEFT_WRIST } else { RIGHT_WRIST };
    top(edit, other) > top(edit, first) && top(edit, other) > top(source, other) + 0.3
}

/// Cosine similarity of two codes.
pub fn cosine(a: &[f32], b: &[f32]) -> f64 {
    let dot: f64 = a.iter().zip(b).map(|(x, y)| (*x as f64) * (*y as f64)).sum();
    let n = |v: &[f32]| v.iter().map(|x| (*x as f64).powi(2)).sum::<f64>().sqrt();
    dot / (n(a) * n(b)).max(1e-12)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_cases_parse_and_bad_ones_are_named() {
        let cases = parse_edit_cases(BUILTIN_EDIT_CASES).unwrap();
        assert!(cases.len() >= 8);
        for kind in ["word swap", "refinement", "re-weighting", "mirroring", "inpainting"] {
            assert!(cases.iter().any(|c| c.name.starts_with(kind)), "no {kind} case");
        }
        let mirror = cases.iter().find(|c| c.name.starts_with("mirroring")).unwrap();
        assert!(matches!(&mirror.edit, CaseEdit::Attention { raised: Some(RIGHT_WRIST), .. }));
        for (text, want) in [
            ("[[case]]\nname = \"x\"\nkind = \"teleport\"\nprompt = \"p\"\ntarget = \"t\"", "unknown kind"),
            ("[[case]]\nname = \"x\"\nkind = \"refine\"\nprompt = \"p\"", "needs a target"),
            ("[[case]]\nname = \"x\"\nkind = \"inpaint\"\nprompt = \"p\"\ntarget = \"t\"", "keep_parts or keep_frames"),
            ("[[case]]\nname = \"x\"\nkind = \"mirror\"\nprompt = \"p\"\ntarget = \"t\"\nmode = \"all\"\nraised = \"up\"", "right or left"),
            ("[[case]]\nname = \"x\"\nkind = \"refine\"\nprompt = \"p\"\ntarget = \"t\"\ncolour = 1", "colour"),
        ] {
            let e = parse_edit_cases(text).unwrap_err().to_string();
            assert!(e.contains(want), "{e}");
        }
    }

    #[test]
    fn the_other_hand_counts_as_raised_only_above_the_first_and_its_own_start() {
        // Two frames of 22 joints at y = 1; wrists set per case.
        let pose = |l: f64, r: f64| {
            let mut p = vec![[0.0, 1.0, 0.0]; 22];
            p[LEFT_WRIST][1] = l;
            p[RIGHT_WRIST][1] = r;
            p
        };
        let source = vec![pose(0.9, 1.8), pose(0.9, 1.6)];
        assert!(raised_other_hand(&source, &[pose(1.7, 1.0)], RIGHT_WRIST));
        assert!(!raised_other_hand(&source, &[pose(1.1, 1.0)], RIGHT_WRIST), "not 0.3 m higher than before");
        assert!(!raised_other_hand(&source, &[pose(1.7, 1.8)], RIGHT_WRIST), "the first hand is still higher");
        assert!((cosine(&[1.0, 0.0], &[1.0, 1.0]) - 0.5f64.sqrt()).abs() < 1e-9);
    }
}
