//! The clips of `../shared/data`: where each file is, its true frame rate,
//! its labels, and the known quirks of individual takes.

use super::DataError;
use std::path::{Path, PathBuf};

/// Labels of a clip, owned (see `captions::Label` for the borrowed view).
#[derive(Debug, Clone, PartialEq)]
pub enum ClipLabel {
    Bandai {
        content: String,
        style: String,
    },
    Cmu {
        description: String,
        sentences: Vec<String>,
    },
    /// An HDM05 motion class (`squat1Reps`, `lieDownFloor`, ...).
    Hdm05 {
        class: String,
    },
}

impl ClipLabel {
    /// The label used for per-label summaries, classifiers and split stratification.
    pub fn content(&self) -> String {
        match self {
            ClipLabel::Bandai { content, .. } => content.clone(),
            // "dance - pirouette, turn" and "dance - jete" share the label "cmu:dance".
            ClipLabel::Cmu { description, .. } => {
                format!("cmu:{}", description.split(" - ").next().unwrap_or(description).trim())
            }
            ClipLabel::Hdm05 { class } => format!("hdm05:{class}"),
        }
    }
    /// The data source, for summaries.
    pub fn source(&self) -> &'static str {
        match self {
            ClipLabel::Bandai { .. } => "bandai-namco",
            ClipLabel::Cmu { .. } => "cmu",
            ClipLabel::Hdm05 { .. } => "hdm05",
        }
    }
    pub fn as_caption_label(&self) -> super::captions::Label<'_> {
        match self {
            ClipLabel::Bandai { content, style } => super::captions::Label::Bandai { content, style },
            ClipLabel::Cmu { description, sentences } => super::captions::Label::Cmu { description, sentences },
            ClipLabel::Hdm05 { class } => super::captions::Label::Hdm05 { class },
        }
    }
}

#[derive(Debug, Clone)]
pub struct SourceClip {
    /// Take identifier, unique over all sources (also the split group).
    pub take: String,
    /// The motion file: BVH, or AMC when `asf` names its skeleton.
    pub path: PathBuf,
    /// The ASF skeleton of an AMC motion.
    pub asf: Option<PathBuf>,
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

fn read_lines(path: &Path) -> Result<super::Lines, DataError> {
    let text = std::fs::read_to_string(path).map_err(DataError::io(path))?;
    Ok(text.lines().map(|l| l.trim().to_string()).filter(|l| !l.is_empty()).collect())
}

/// Every clip of one Bandai Namco dataset folder, sorted by name.
pub fn bandai_clips(dir: &Path) -> Result<Vec<SourceClip>, DataError> {
    let folder = dir.file_name().and_then(|n| n.to_str()).unwrap_or("").to_string();
    let strip = |s: &str| s.strip_prefix(&format!("{folder}_")).unwrap_or(s).to_string();
    let contents: Vec<String> = read_lines(&dir.join("content_label.txt"))?.iter().map(|s| strip(s)).collect();
    let styles: Vec<String> = read_lines(&dir.join("style_label.txt"))?.iter().map(|s| strip(s)).collect();
    let data = dir.join("data");
    let mut names: Vec<String> = std::fs::read_dir(&data)
        .map_err(DataError::io(&data))?
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter_map(|n| n.strip_suffix(".bvh.gz").map(str::to_string))
        .collect();
    names.sort();
    names
        .into_iter()
        .map(|name| {
            let json_path = data.join(format!("{name}.json"));
            let json: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(&json_path).map_err(DataError::io(&json_path))?)
                    .map_err(|source| DataError::Json { path: json_path.clone(), source })?;
            let idx = |k: &str, n: usize| -> Result<usize, DataError> {
                json[k]
                    .as_u64()
                    .map(|v| v as usize)
                    .filter(|&v| v < n)
                    .ok_or_else(|| DataError::invalid(&json_path, format!("bad \"{k}\" index")))
            };
            let mut content = contents[idx("content", contents.len())?].clone();
            if BANDAI_TURN_SWAPPED.contains(&name.as_str()) {
                content = if content.ends_with("left") {
                    content.replace("left", "right")
                } else {
                    content.replace("right", "left")
                };
            }
            let style = styles[idx("style", styles.len())?].clone();
            let trim_end = if BANDAI_TURN_BACK_AT_END.contains(&name.as_str()) { 1.0 } else { 0.0 };
            Ok(SourceClip {
                take: name.clone(),
                path: data.join(format!("{name}.bvh.gz")),
                asf: None,
                fps: None,
                label: ClipLabel::Bandai { content, style },
                trim_end,
            })
        })
        .collect()
}

/// Rows of a tab-separated file after its header, split into columns, with 1-based line numbers;
/// rows with fewer than `min` columns are an error naming the file and line.
fn tsv_rows(tsv: &Path, min: usize) -> Result<Vec<(usize, super::Lines)>, DataError> {
    let text = std::fs::read_to_string(tsv).map_err(DataError::io(tsv))?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        if line.trim().is_empty() {
            continue;
        }
        let cols: Vec<String> = line.trim_end_matches('\r').split('\t').map(str::to_string).collect();
        if cols.len() < min {
            let message = format!("{} columns, expected at least {min}", cols.len());
            return Err(DataError::Line { path: tsv.into(), line: i + 1, message });
        }
        out.push((i + 1, cols));
    }
    Ok(out)
}

fn parse_fps(tsv: &Path, line: usize, s: &str) -> Result<f64, DataError> {
    s.trim().parse::<f64>().ok().filter(|v| *v > 0.0 && v.is_finite()).ok_or_else(|| DataError::Line {
        path: tsv.into(),
        line,
        message: format!("bad frame rate {s:?}"),
    })
}

/// How the takes of one CMU folder are stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CmuFormat {
    /// `<dir>/bvh/SS_TT.bvh.gz` (the first folder's layout).
    BvhSubfolder,
    /// `<dir>/SS_TT.bvh.gz`.
    Bvh,
    /// `<dir>/SS_TT.amc.gz` with the subject's skeleton `<dir>/SS.asf`.
    Amc,
}

/// The CMU takes listed in a folder's `takes.tsv` (broken ones left out), with their true frame rates.
pub fn cmu_clips_in(dir: &Path, format: CmuFormat) -> Result<Vec<SourceClip>, DataError> {
    let tsv = dir.join("takes.tsv");
    let mut out = Vec::new();
    for (line, cols) in tsv_rows(&tsv, 3)? {
        let take = cols[0].trim().to_string();
        if CMU_BROKEN.contains(&take.as_str()) {
            continue;
        }
        let fps = parse_fps(&tsv, line, &cols[1])?;
        let sentences = cols
            .get(3)
            .map(|s| s.split(" | ").map(|t| t.trim().to_string()).filter(|t| !t.is_empty()).collect())
            .unwrap_or_default();
        let subject = take.split('_').next().unwrap_or("").to_string();
        let (path, asf) = match format {
            CmuFormat::BvhSubfolder => (dir.join("bvh").join(format!("{take}.bvh.gz")), None),
            CmuFormat::Bvh => (dir.join(format!("{take}.bvh.gz")), None),
            CmuFormat::Amc => (dir.join(format!("{take}.amc.gz")), Some(dir.join(format!("{subject}.asf")))),
        };
        out.push(SourceClip {
            take: format!("cmu_{take}"),
            path,
            asf,
            fps: Some(fps),
            label: ClipLabel::Cmu { description: cols[2].trim().to_string(), sentences },
            trim_end: 0.0,
        });
    }
    Ok(out)
}

/// The CMU BVH takes of `<dir>/takes.tsv` and `<dir>/bvh/`.
pub fn cmu_clips(dir: &Path) -> Result<Vec<SourceClip>, DataError> {
    cmu_clips_in(dir, CmuFormat::BvhSubfolder)
}

/// The HDM05 clips of `clips.tsv` (clip, actor, class, frame rate), each with its actor's skeleton.
pub fn hdm05_clips(dir: &Path) -> Result<Vec<SourceClip>, DataError> {
    let tsv = dir.join("clips.tsv");
    tsv_rows(&tsv, 4)?
        .into_iter()
        .map(|(line, cols)| {
            let (clip, actor, class) = (cols[0].trim(), cols[1].trim(), cols[2].trim());
            Ok(SourceClip {
                take: clip.to_string(),
                path: dir.join(format!("{clip}.amc.gz")),
                asf: Some(dir.join(format!("HDM_{actor}.asf"))),
                fps: Some(parse_fps(&tsv, line, &cols[3])?),
                label: ClipLabel::Hdm05 { class: class.to_string() },
                trim_end: 0.0,
            })
        })
        .collect()
}

/// All clips of the shared data folder: both Bandai Namco datasets, the CMU takes
/// in its three folders (BVH, ASF/AMC, the iClone rig) and the HDM05 clips.
pub fn all_clips(shared_data: &Path) -> Result<Vec<SourceClip>, DataError> {
    let mut clips = bandai_clips(&shared_data.join("bandai-namco/dataset-1"))?;
    clips.extend(bandai_clips(&shared_data.join("bandai-namco/dataset-2"))?);
    clips.extend(cmu_clips(&shared_data.join("cmu"))?);
    clips.extend(cmu_clips_in(&shared_data.join("cmu/amc"), CmuFormat::Amc)?);
    clips.extend(cmu_clips_in(&shared_data.join("cmu/iclone-bvh"), CmuFormat::Bvh)?);
    clips.extend(hdm05_clips(&shared_data.join("hdm05"))?);
    Ok(clips)
}
