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

use super::captions::{humanml3d_line, mirror_caption, CaptionParts};
use super::convert::convert_clip;
use super::npy;
use super::sources::{ClipLabel, SourceClip};
use super::DataError;
use crate::motion::features::{process_file, recover_from_ric, FEET_THRESHOLD};
use crate::motion::kinematics::mirror;
use crate::motion::normalize::Normalizer;
use crate::motion::{Features, Pose};
use crate::skeleton::HUMANML3D;
use std::collections::BTreeMap;
use std::path::Path;

/// Shortest clip written, in feature frames (HumanML3D's `min_motion_len`, 2 s):
/// shorter takes are padded to it (see [`pad_short`]).
pub const MIN_FRAMES: usize = 40;
/// Shortest take kept at all, in feature frames (0.5 s): HDM05's single hops last 0.8 s.
pub const MIN_TAKE_FRAMES: usize = 8;
/// A take whose feet stay this far (metres) above its lowest point for longer than
/// [`MAX_AIRBORNE_S`] is on something the data does not show (CMU's playground
/// takes climb, hang and sit on equipment).
pub const AIRBORNE_HEIGHT: f64 = 0.25;
pub const MAX_AIRBORNE_S: f64 = 1.0;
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
    /// The data source (`bandai-namco`, `cmu`, `hdm05`).
    pub source: &'static str,
    /// Frames of held first/last pose added to reach [`MIN_FRAMES`].
    pub padded: usize,
}

#[derive(Debug, Default)]
pub struct Summary {
    pub clips: usize,
    pub frames: usize,
    pub per_split: BTreeMap<&'static str, usize>,
    pub captions_per_label: BTreeMap<String, usize>,
    pub clips_per_label: BTreeMap<String, usize>,
    pub clips_per_source: BTreeMap<&'static str, usize>,
    /// Clips padded to [`MIN_FRAMES`] with their own first and last pose.
    pub padded: usize,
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
        writeln!(f, "per source: {:?}", self.clips_per_source)?;
        writeln!(
            f,
            "{} clips shorter than {MIN_FRAMES} frames padded with their own first and last pose",
            self.padded
        )?;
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
            let s = if i < test {
                Split::Test
            } else if i < test + val {
                Split::Val
            } else {
                Split::Train
            };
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

/// Hold the first and last pose (half the missing frames each) so a take of at least
/// [`MIN_TAKE_FRAMES`] reaches [`MIN_FRAMES`]: the VAE downsamples time by 4 and the
/// denoiser's length buckets start at 2 s, and a held pose is a real pose of the
/// performer (HumanML3D's clips, too, often start and end standing still).
pub fn pad_short(joints: &[Pose]) -> (Vec<Pose>, usize) {
    let missing = (MIN_FRAMES + 1).saturating_sub(joints.len());
    if missing == 0 || joints.is_empty() {
        return (joints.to_vec(), 0);
    }
    let before = missing / 2;
    let mut out = vec![joints[0].clone(); before];
    out.extend_from_slice(joints);
    out.extend(std::iter::repeat_n(joints[joints.len() - 1].clone(), missing - before));
    (out, missing)
}

/// The longest run of frames (seconds at 20 fps) in which every foot joint is more
/// than [`AIRBORNE_HEIGHT`] above the take's lowest point.
pub fn longest_airborne(joints: &[Pose]) -> f64 {
    let floor = joints.iter().flatten().map(|p| p[1]).fold(f64::INFINITY, f64::min);
    let (mut run, mut best) = (0usize, 0usize);
    for p in joints {
        let foot = [7, 8, 10, 11].iter().map(|&j| p[j][1]).fold(f64::INFINITY, f64::min);
        run = if foot - floor > AIRBORNE_HEIGHT { run + 1 } else { 0 };
        best = best.max(run);
    }
    best as f64 / super::convert::FPS
}

/// The content label of a left-right mirrored copy: a mirrored wave-left-hand is a
/// wave-right-hand; HDM05's camel-case classes say their mirror in the caption parts.
fn mirrored_content(label: &ClipLabel, parts: &CaptionParts) -> String {
    match label {
        ClipLabel::Hdm05 { class } => format!("hdm05:{}", parts.mirrored_hdm05_class(class)),
        other => mirror_caption(&other.content()),
    }
}

/// Convert one take into named clips (windows and mirrors) with captions.
pub fn build_take(clip: &SourceClip, parts: &CaptionParts) -> Result<Vec<BuiltClip>, DataError> {
    let joints = convert_clip(clip)?;
    if joints.len() < MIN_TAKE_FRAMES + 1 {
        let message = format!("{} frames at 20 fps, shorter than the minimum {}", joints.len(), MIN_TAKE_FRAMES + 1);
        return Err(DataError::invalid(&clip.path, message));
    }
    let air = longest_airborne(&joints);
    if air > MAX_AIRBORNE_S {
        return Err(DataError::invalid(
            &clip.path,
            format!(
                "feet more than {AIRBORNE_HEIGHT} m above the floor for {air:.1} s (climbing or sitting on something the data does not show)"
            ),
        ));
    }
    let (joints, padded) = pad_short(&joints);
    let ws = windows(&joints);
    let base = clip.take.replace("dataset-1_", "bn1_").replace("dataset-2_", "bn2_");
    let captions = parts
        .captions_for(&clip.label.as_caption_label(), stable_hash(&clip.take))
        .map_err(|source| DataError::Caption { path: clip.path.clone(), source })?;
    let mut out = Vec::new();
    for (k, w) in ws.iter().enumerate() {
        let name = if ws.len() > 1 { format!("{base}_w{k}") } else { base.clone() };
        for mirrored in [false, true] {
            let pos = if mirrored { mirror(&HUMANML3D, w) } else { w.to_vec() };
            let (features, _) = process_file(&HUMANML3D, &pos, FEET_THRESHOLD)
                .map_err(|source| DataError::Motion { path: clip.path.clone(), source })?;
            out.push(BuiltClip {
                name: if mirrored { format!("M{name}") } else { name.clone() },
                take: clip.take.clone(),
                content: if mirrored { mirrored_content(&clip.label, parts) } else { clip.label.content() },
                features,
                captions: if mirrored {
                    captions.iter().map(|c| mirror_caption(c)).collect()
                } else {
                    captions.clone()
                },
                source: clip.label.source(),
                padded,
            });
        }
    }
    Ok(out)
}

fn write_clip(out: &Path, c: &BuiltClip) -> Result<(), DataError> {
    let f = &c.features;
    npy::write(&out.join("new_joint_vecs").join(format!("{}.npy", c.name)), &[f.frames(), f.dim], &f.data)?;
    let joints: Vec<f32> = recover_from_ric(f, 22).iter().flatten().flatten().map(|&v| v as f32).collect();
    npy::write(&out.join("new_joints").join(format!("{}.npy", c.name)), &[f.frames(), 22, 3], &joints)?;
    let text: String = c.captions.iter().map(|s| humanml3d_line(s) + "\n").collect();
    let path = out.join("texts").join(format!("{}.txt", c.name));
    std::fs::write(&path, text).map_err(DataError::io(&path))
}

/// Build the dataset folder from the given source clips, captioned from `parts`. Clips that fail are
/// reported in the summary; the others are written.
pub fn build(
    clips: &[SourceClip],
    out: &Path,
    parts: &CaptionParts,
    mut progress: impl FnMut(usize, usize, &str),
) -> Result<Summary, DataError> {
    for d in ["new_joints", "new_joint_vecs", "texts"] {
        std::fs::create_dir_all(out.join(d)).map_err(DataError::io(&out.join(d)))?;
    }
    let mut summary = Summary::default();
    let mut built = Vec::new();
    for (i, clip) in clips.iter().enumerate() {
        progress(i, clips.len(), &clip.take);
        match build_take(clip, parts) {
            Ok(v) => built.extend(v),
            Err(e) => summary.errors.push(e.to_string()),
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
        *summary.clips_per_source.entry(c.source).or_default() += 1;
        summary.padded += (c.padded > 0) as usize;
        *summary.captions_per_label.entry(c.content.clone()).or_default() += c.captions.len();
    }
    for (file, names) in &lists {
        let text: String = names.iter().map(|n| format!("{n}\n")).collect();
        std::fs::write(out.join(file), text).map_err(DataError::io(&out.join(file)))?;
        if *file != "all.txt" {
            summary.per_split.insert(file, names.len());
        }
    }
    // Content labels (Bandai Namco's, or `cmu:<description>`) for the label classifier.
    let labels: String = built.iter().map(|c| format!("{}\t{}\n", c.name, c.content)).collect();
    std::fs::write(out.join(LABELS_FILE), labels).map_err(DataError::io(&out.join(LABELS_FILE)))?;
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
        assert!(w.iter().all(|w| w.len() - 1 <= MAX_FRAMES && w.len() > MIN_FRAMES));
        assert_eq!(windows(&clip[..100]).len(), 1);
    }

    #[test]
    fn short_takes_are_padded_with_their_own_poses() {
        let take: Vec<Pose> = (0..17).map(|t| vec![[t as f64, 1.0, 0.0]; 22]).collect();
        let (p, n) = pad_short(&take);
        assert_eq!((p.len(), n), (MIN_FRAMES + 1, MIN_FRAMES + 1 - 17));
        assert_eq!(p[0], take[0]);
        assert_eq!(p[n / 2], take[0]);
        assert_eq!(p[n / 2 + 16], take[16]);
        assert_eq!(p[MIN_FRAMES], take[16]);
        let long: Vec<Pose> = (0..60).map(|_| vec![[0.0; 3]; 22]).collect();
        assert_eq!(pad_short(&long), (long.clone(), 0));
    }

    #[test]
    fn airborne_runs() {
        // Standing, then 30 frames (1.5 s) with the feet 0.5 m up, then 5 frames (a jump).
        let pose = |h: f64| -> Pose {
            (0..22).map(|j| [0.0, h + if [7, 8, 10, 11].contains(&j) { 0.0 } else { 1.0 }, 0.0]).collect()
        };
        let mut t: Vec<Pose> = (0..20).map(|_| pose(0.0)).collect();
        t.extend((0..30).map(|_| pose(0.5)));
        t.extend((0..10).map(|_| pose(0.0)));
        t.extend((0..5).map(|_| pose(0.4)));
        assert!((longest_airborne(&t) - 1.5).abs() < 1e-9);
        assert!((longest_airborne(&t[50..]) - 0.25).abs() < 1e-9);
    }
}
