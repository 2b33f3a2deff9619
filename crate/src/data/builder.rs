//! The dataset builder: shared motion capture in, a HumanML3D-format folder out.
//!
//! ```text
//! out/new_joints/NAME.npy      (F, 22, 3) joints recovered from the features
//! out/new_joint_vecs/NAME.npy  (F, 263)   features
//! out/texts/NAME.txt           caption#tokens#0.0#0.0 per line
//! out/Mean.npy, out/Std.npy    (263,)     statistics of the train split
//! out/{train,val,test,all}.txt clip names
//! ```
//! Mirrored copies are named `M` + NAME, as in HumanML3D. Takes longer than
//! 196 frames (9.8 s, HumanML3D's longest) are cut into equal windows
//! `NAME_w0`, `NAME_w1`, ...; a take, its windows and their mirrors always
//! land in the same split.

use super::captions::{captions_for, humanml3d_line, mirror_caption};
use super::convert::convert_clip;
use super::npy;
use super::sources::SourceClip;
use crate::motion::features::{process_file, recover_from_ric, FEET_THRESHOLD};
use crate::motion::kinematics::mirror;
use crate::motion::normalize::Normalizer;
use crate::motion::{Features, Pose};
use crate::skeleton::HUMANML3D;
use std::collections::BTreeMap;
use std::path::Path;

/// Shortest clip kept, in feature frames (HumanML3D's `min_motion_len`).
pub const MIN_FRAMES: usize = 40;
/// Longest clip, in feature frames (HumanML3D's `max_motion_length`).
pub const MAX_FRAMES: usize = 196;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Split {
    Train,
    Val,
    Test,
}

impl Split {
    pub fn file(&self) -> &'static str {
        match self {
            Split::Train => "train.txt",
            Split::Val => "val.txt",
            Split::Test => "test.txt",
        }
    }
}

/// `name<TAB>content label` per clip, beside the split lists.
pub const LABELS_FILE: &str = "labels.tsv";

/// A converted clip ready to be written.
#[derive(Debug, Clone)]
pub struct BuiltClip {
    pub name: String,
    pub take: String,
    pub content: String,
    pub features: Features,
    pub captions: Vec<String>,
}

#[derive(Debug, Default)]
pub struct Summary {
    pub clips: usize,
    pub frames: usize,
    pub per_split: BTreeMap<&'static str, usize>,
    pub captions_per_label: BTreeMap<String, usize>,
    pub clips_per_label: BTreeMap<String, usize>,
    pub errors: Vec<String>,
}

impl Summary {
    pub fn hours(&self) -> f64 {
        self.frames as f64 / super::convert::FPS / 3600.0
    }
}

impl std::fmt::Display for Summary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "clips: {} (with mirrors), frames: {}, hours: {:.2}", self.clips, self.frames, self.hours())?;
        writeln!(f, "split: {:?}", self.per_split)?;
        writeln!(f, "{:32} {:>6} {:>9}", "label", "clips", "captions")?;
        for (label, n) in &self.clips_per_label {
            writeln!(f, "{label:32} {n:>6} {:>9}", self.captions_per_label.get(label).unwrap_or(&0))?;
        }
        if !self.errors.is_empty() {
            writeln!(f, "{} clips skipped:", self.errors.len())?;
            for e in &self.errors {
                writeln!(f, "  {e}")?;
            }
        }
        Ok(())
    }
}

/// FNV-1a: a hash that stays the same across platforms and releases.
pub fn stable_hash(s: &str) -> u64 {
    s.bytes().fold(0xcbf29ce484222325u64, |h, b| (h ^ b as u64).wrapping_mul(0x100000001b3))
}

/// Split takes per content label: a label with one take trains only; with
/// two, one goes to test; otherwise about 15 % test and 10 % val, in the
/// order of the takes' hashes.
pub fn assign_splits(takes: &BTreeMap<String, String>) -> BTreeMap<String, Split> {
    let mut by_label: BTreeMap<&str, Vec<&str>> = BTreeMap::new();
    for (take, label) in takes {
        by_label.entry(label).or_default().push(take);
    }
    let mut out = BTreeMap::new();
    for (_, mut v) in by_label {
        v.sort_by_key(|t| (stable_hash(t), t.to_string()));
        let n = v.len();
        let (test, val) = match n {
            1 => (0, 0),
            2 => (1, 0),
            _ => (((n as f64 * 0.15).round() as usize).max(1), ((n as f64 * 0.10).round() as usize).max(1)),
        };
        for (i, t) in v.into_iter().enumerate() {
            let s = if i < test { Split::Test } else if i < test + val { Split::Val } else { Split::Train };
            out.insert(t.to_string(), s);
        }
    }
    out
}

/// Cut a clip of F position frames into windows of at most MAX_FRAMES + 1 frames.
fn windows(joints: &[Pose]) -> Vec<&[Pose]> {
    let feats = joints.len().saturating_sub(1);
    let n = feats.div_ceil(MAX_FRAMES).max(1);
    let len = feats / n;
    (0..n).map(|k| &joints[k * len..k * len + len + 1]).collect()
}

/// Convert one take into named clips (windows and mirrors) with captions.
pub fn build_take(clip: &SourceClip) -> Result<Vec<BuiltClip>, String> {
    let joints = convert_clip(clip)?;
    if joints.len() < MIN_FRAMES + 1 {
        return Err(format!("{}: {} frames at 20 fps, shorter than the minimum {}", clip.path.display(), joints.len(), MIN_FRAMES + 1));
    }
    let ws = windows(&joints);
    let base = clip.take.replace("dataset-1_", "bn1_").replace("dataset-2_", "bn2_");
    let captions = captions_for(&clip.label.as_caption_label(), stable_hash(&clip.take))?;
    let mut out = Vec::new();
    for (k, w) in ws.iter().enumerate() {
        let name = if ws.len() > 1 { format!("{base}_w{k}") } else { base.clone() };
        for mirrored in [false, true] {
            let pos = if mirrored { mirror(&HUMANML3D, w) } else { w.to_vec() };
            let (features, _) = process_file(&HUMANML3D, &pos, FEET_THRESHOLD).map_err(|e| format!("{}: {e}", clip.path.display()))?;
            out.push(BuiltClip {
                name: if mirrored { format!("M{name}") } else { name.clone() },
                take: clip.take.clone(),
                // A mirrored wave-left-hand is a wave-right-hand.
                content: if mirrored { mirror_caption(&clip.label.content()) } else { clip.label.content() },
                features,
                captions: if mirrored { captions.iter().map(|c| mirror_caption(c)).collect() } else { captions.clone() },
            });
        }
    }
    Ok(out)
}

fn write_clip(out: &Path, c: &BuiltClip) -> Result<(), String> {
    let f = &c.features;
    npy::write(&out.join("new_joint_vecs").join(format!("{}.npy", c.name)), &[f.frames(), f.dim], &f.data)?;
    let joints: Vec<f32> = recover_from_ric(f, 22).iter().flatten().flatten().map(|&v| v as f32).collect();
    npy::write(&out.join("new_joints").join(format!("{}.npy", c.name)), &[f.frames(), 22, 3], &joints)?;
    let text: String = c.captions.iter().map(|s| humanml3d_line(s) + "\n").collect();
    std::fs::write(out.join("texts").join(format!("{}.txt", c.name)), text).map_err(|e| format!("{}: {e}", c.name))
}

/// Build the dataset folder from the given source clips. Clips that fail are
/// reported in the summary; the others are written.
pub fn build(clips: &[SourceClip], out: &Path, mut progress: impl FnMut(usize, usize, &str)) -> Result<Summary, String> {
    for d in ["new_joints", "new_joint_vecs", "texts"] {
        std::fs::create_dir_all(out.join(d)).map_err(|e| format!("{}: {e}", out.join(d).display()))?;
    }
    let mut summary = Summary::default();
    let mut built = Vec::new();
    for (i, clip) in clips.iter().enumerate() {
        progress(i, clips.len(), &clip.take);
        match build_take(clip) {
            Ok(v) => built.extend(v),
            Err(e) => summary.errors.push(e),
        }
    }
    let takes: BTreeMap<String, String> = built.iter().map(|c| (c.take.clone(), c.content.clone())).collect();
    let splits = assign_splits(&takes);
    let mut lists: BTreeMap<&'static str, Vec<String>> = BTreeMap::new();
    let mut train = Vec::new();
    for c in &built {
        write_clip(out, c)?;
        let s = splits[&c.take];
        lists.entry(s.file()).or_default().push(c.name.clone());
        lists.entry("all.txt").or_default().push(c.name.clone());
        if s == Split::Train {
            train.push(&c.features);
        }
        summary.clips += 1;
        summary.frames += c.features.frames();
        *summary.clips_per_label.entry(c.content.clone()).or_default() += 1;
        *summary.captions_per_label.entry(c.content.clone()).or_default() += c.captions.len();
    }
    for (file, names) in &lists {
        let text: String = names.iter().map(|n| format!("{n}\n")).collect();
        std::fs::write(out.join(file), text).map_err(|e| format!("{file}: {e}"))?;
        if *file != "all.txt" {
            summary.per_split.insert(file, names.len());
        }
    }
    // Content labels (Bandai Namco's, or `cmu:<description>`) for the label classifier.
    let labels: String = built.iter().map(|c| format!("{}\t{}\n", c.name, c.content)).collect();
    std::fs::write(out.join(LABELS_FILE), labels).map_err(|e| format!("{LABELS_FILE}: {e}"))?;
    let norm = Normalizer::fit(&train, 22)?;
    npy::write(&out.join("Mean.npy"), &[norm.dim()], &norm.mean)?;
    npy::write(&out.join("Std.npy"), &[norm.dim()], &norm.std)?;
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splits_are_by_label_and_deterministic() {
        let mut takes = BTreeMap::new();
        for i in 0..40 {
            takes.insert(format!("walk_{i:03}"), "walk".to_string());
        }
        takes.insert("kick_001".into(), "kick".into());
        takes.insert("call_001".into(), "call".into());
        takes.insert("call_002".into(), "call".into());
        let a = assign_splits(&takes);
        assert_eq!(a, assign_splits(&takes));
        assert_eq!(a["kick_001"], Split::Train);
        assert_eq!(a.iter().filter(|(t, s)| t.starts_with("call") && **s == Split::Test).count(), 1);
        let walk_test = a.iter().filter(|(t, s)| t.starts_with("walk") && **s == Split::Test).count();
        assert_eq!(walk_test, 6);
    }

    #[test]
    fn windows_cover_long_clips() {
        let clip: Vec<Pose> = (0..500).map(|_| vec![[0.0; 3]; 22]).collect();
        let w = windows(&clip);
        assert_eq!(w.len(), 3);
        assert!(w.iter().all(|w| w.len() - 1 <= MAX_FRAMES && w.len() - 1 >= MIN_FRAMES));
        assert_eq!(windows(&clip[..100]).len(), 1);
    }
}
