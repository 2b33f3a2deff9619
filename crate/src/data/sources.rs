//! The clips of `../shared/data`: where each file is, its true frame rate,
//! its labels, and the known quirks of individual takes.

use std::path::{Path, PathBuf};

/// Labels of a clip, owned (see `captions::Label` for the borrowed view).
#[derive(Debug, Clone, PartialEq)]
pub enum ClipLabel {
    Bandai { content: String, style: String },
    Cmu { description: String, sentences: Vec<String> },
}

impl ClipLabel {
    /// The label used for per-label summaries, classifiers and split stratification.
    pub fn content(&self) -> String {
        match self {
            ClipLabel::Bandai { content, .. } => content.clone(),
            ClipLabel::Cmu { description, .. } => format!("cmu:{description}"),
        }
    }
    pub fn as_caption_label(&self) -> super::captions::Label<'_> {
        match self {
            ClipLabel::Bandai { content, style } => super::captions::Label::Bandai { content, style },
            ClipLabel::Cmu { description, sentences } => super::captions::Label::Cmu { description, sentences },
        }
    }
}

#[derive(Debug, Clone)]
pub struct SourceClip {
    /// Take identifier, unique over all sources (also the split group).
    pub take: String,
    pub path: PathBuf,
    /// Capture frame rate; `None` trusts the file header.
    pub fps: Option<f64>,
    pub label: ClipLabel,
    /// Seconds to cut from the end (takes that wander off after the action).
    pub trim_end: f64,
}

/// CMU takes left out: 07_12 (feet rise to 0.8 m) and 09_10 (joints jump more than 20 m/s).
pub const CMU_BROKEN: [&str; 2] = ["07_12", "09_10"];

/// Bandai takes whose turn goes the other way than their label.
const BANDAI_TURN_SWAPPED: [&str; 4] = [
    "dataset-2_walk-turn-left_masculine_006",
    "dataset-2_walk-turn-left_masculine_007",
    "dataset-2_walk-turn-right_masculine_006",
    "dataset-2_walk-turn-right_masculine_007",
];

/// Bandai takes that turn back 140-180° in their last second.
const BANDAI_TURN_BACK_AT_END: [&str; 3] = [
    "dataset-2_walk-turn-right_normal_004",
    "dataset-2_walk-turn-right_normal_032",
    "dataset-2_walk-turn-right_normal_033",
];

fn read_lines(path: &Path) -> Result<Vec<String>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(text.lines().map(|l| l.trim().to_string()).filter(|l| !l.is_empty()).collect())
}

/// Every clip of one Bandai Namco dataset folder, sorted by name.
pub fn bandai_clips(dir: &Path) -> Result<Vec<SourceClip>, String> {
    let folder = dir.file_name().and_then(|n| n.to_str()).unwrap_or("").to_string();
    let strip = |s: &str| s.strip_prefix(&format!("{folder}_")).unwrap_or(s).to_string();
    let contents: Vec<String> = read_lines(&dir.join("content_label.txt"))?.iter().map(|s| strip(s)).collect();
    let styles: Vec<String> = read_lines(&dir.join("style_label.txt"))?.iter().map(|s| strip(s)).collect();
    let data = dir.join("data");
    let mut names: Vec<String> = std::fs::read_dir(&data)
        .map_err(|e| format!("{}: {e}", data.display()))?
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter_map(|n| n.strip_suffix(".bvh.gz").map(str::to_string))
        .collect();
    names.sort();
    names
        .into_iter()
        .map(|name| {
            let json_path = data.join(format!("{name}.json"));
            let json: serde_json::Value = serde_json::from_str(
                &std::fs::read_to_string(&json_path).map_err(|e| format!("{}: {e}", json_path.display()))?,
            )
            .map_err(|e| format!("{}: {e}", json_path.display()))?;
            let idx = |k: &str, n: usize| -> Result<usize, String> {
                json[k].as_u64().map(|v| v as usize).filter(|&v| v < n).ok_or(format!("{}: bad \"{k}\" index", json_path.display()))
            };
            let mut content = contents[idx("content", contents.len())?].clone();
            if BANDAI_TURN_SWAPPED.contains(&name.as_str()) {
                content = if content.ends_with("left") { content.replace("left", "right") } else { content.replace("right", "left") };
            }
            let style = styles[idx("style", styles.len())?].clone();
            let trim_end = if BANDAI_TURN_BACK_AT_END.contains(&name.as_str()) { 1.0 } else { 0.0 };
            Ok(SourceClip { take: name.clone(), path: data.join(format!("{name}.bvh.gz")), fps: None, label: ClipLabel::Bandai { content, style }, trim_end })
        })
        .collect()
}

/// The CMU takes listed in `takes.tsv` (broken ones left out), with their true frame rates.
pub fn cmu_clips(dir: &Path) -> Result<Vec<SourceClip>, String> {
    let tsv = dir.join("takes.tsv");
    let mut out = Vec::new();
    for (i, line) in read_lines(&tsv)?.iter().enumerate().skip(1) {
        let cols: Vec<&str> = line.split('\t').collect();
        if cols.len() < 3 {
            return Err(format!("{}: line {} has {} columns, expected 3 or 4", tsv.display(), i + 1, cols.len()));
        }
        let take = cols[0].to_string();
        if CMU_BROKEN.contains(&take.as_str()) {
            continue;
        }
        let fps: f64 = cols[1].parse().map_err(|_| format!("{}: line {}: bad frame rate {:?}", tsv.display(), i + 1, cols[1]))?;
        let sentences = cols.get(3).map(|s| s.split(" | ").map(|t| t.trim().to_string()).filter(|t| !t.is_empty()).collect()).unwrap_or_default();
        out.push(SourceClip {
            take: format!("cmu_{take}"),
            path: dir.join("bvh").join(format!("{take}.bvh.gz")),
            fps: Some(fps),
            label: ClipLabel::Cmu { description: cols[2].trim().to_string(), sentences },
            trim_end: 0.0,
        });
    }
    Ok(out)
}

/// All clips of the shared data folder: both Bandai Namco datasets and the CMU takes.
pub fn all_clips(shared_data: &Path) -> Result<Vec<SourceClip>, String> {
    let mut clips = bandai_clips(&shared_data.join("bandai-namco/dataset-1"))?;
    clips.extend(bandai_clips(&shared_data.join("bandai-namco/dataset-2"))?);
    clips.extend(cmu_clips(&shared_data.join("cmu"))?);
    Ok(clips)
}
