//! A loader for any folder in HumanML3D's format (this project's builder
//! output, or the real HumanML3D / KIT-ML where a user has them).

use super::captions::{parse_humanml3d_line, CaptionLine};
use super::npy;
use super::DataError;
use crate::motion::normalize::Normalizer;
use crate::motion::Features;
use std::path::{Path, PathBuf};

/// One motion with its captions. Captions tagged with a time span in the
/// text file (start/end in seconds, not both 0) become clips of their own,
/// named `NAME#start#end`, as the official loaders do.
#[derive(Debug, Clone)]
pub struct Clip {
    pub name: String,
    pub features: Features,
    pub captions: Vec<CaptionLine>,
}

#[derive(Debug, Clone)]
pub struct Dataset {
    pub root: PathBuf,
    pub clips: Vec<Clip>,
    pub normalizer: Normalizer,
    pub skipped: Vec<String>,
}

/// Frame rate of the folder's features (HumanML3D 20, KIT-ML 12.5).
pub fn fps_of(dim: usize) -> f64 {
    if dim == 251 {
        12.5
    } else {
        20.0
    }
}

fn read_names(path: &Path) -> Result<super::Lines, DataError> {
    let text = std::fs::read_to_string(path).map_err(DataError::io(path))?;
    Ok(text.lines().map(str::trim).filter(|l| !l.is_empty()).map(str::to_string).collect())
}

pub fn load_normalizer(root: &Path) -> Result<Normalizer, DataError> {
    let mean = npy::read(&root.join("Mean.npy"))?;
    let std = npy::read(&root.join("Std.npy"))?;
    Normalizer::new(mean.data, std.data).map_err(|source| DataError::Motion { path: root.into(), source })
}

/// Content labels by clip name.
pub type Labels = std::collections::HashMap<String, String>;

/// The content label of every clip (`labels.tsv`, written by the builder),
/// by clip name. Span clips (`NAME#start#end`) take their motion's label.
pub fn load_labels(root: &Path) -> Result<Labels, DataError> {
    let path = root.join(super::builder::LABELS_FILE);
    let text = std::fs::read_to_string(&path).map_err(|source| DataError::Dataset { path: path.clone(), source })?;
    text.lines()
        .filter(|l| !l.trim().is_empty())
        .enumerate()
        .map(|(i, l)| {
            let (name, label) = l.split_once('\t').ok_or_else(|| DataError::Line {
                path: path.clone(),
                line: i + 1,
                message: "not NAME<TAB>LABEL".into(),
            })?;
            Ok((name.to_string(), label.trim().to_string()))
        })
        .collect()
}

/// The label of a clip from [`load_labels`]' table.
pub fn label_of<'a>(labels: &'a Labels, clip: &str) -> Option<&'a str> {
    labels.get(clip.split('#').next().unwrap_or(clip)).map(String::as_str)
}

/// Load one split (`train`, `val`, `test`, `all`). Clips shorter than
/// `min_frames` are skipped and listed; a missing or malformed file is an
/// error naming it.
pub fn load_split(root: &Path, split: &str, min_frames: usize) -> Result<Dataset, DataError> {
    let normalizer = load_normalizer(root)?;
    let dim = normalizer.dim();
    let mut clips = Vec::new();
    let mut skipped = Vec::new();
    for name in read_names(&root.join(format!("{split}.txt")))? {
        let vec_path = root.join("new_joint_vecs").join(format!("{name}.npy"));
        let a = npy::read(&vec_path)?;
        if a.shape.len() != 2 || a.shape[1] != dim {
            return Err(DataError::invalid(&vec_path, format!("shape {:?}, expected (frames, {dim})", a.shape)));
        }
        if a.data.iter().any(|v| !v.is_finite()) {
            return Err(DataError::invalid(&vec_path, "contains NaN or infinity"));
        }
        let features = Features { dim, data: a.data };
        let text_path = root.join("texts").join(format!("{name}.txt"));
        let text = std::fs::read_to_string(&text_path).map_err(DataError::io(&text_path))?;
        let lines: Vec<CaptionLine> = text
            .lines()
            .filter(|l| !l.trim().is_empty())
            .enumerate()
            .map(|(i, l)| {
                parse_humanml3d_line(l).map_err(|e| DataError::Line {
                    path: text_path.clone(),
                    line: i + 1,
                    message: e.to_string(),
                })
            })
            .collect::<Result<_, _>>()?;
        let fps = fps_of(dim);
        let (whole, spans): (Vec<_>, Vec<_>) = lines.into_iter().partition(|c| c.start == 0.0 && c.end == 0.0);
        let mut push = |name: String, f: Features, caps: Vec<CaptionLine>| {
            if f.frames() < min_frames {
                skipped.push(format!("{name}: {} frames < {min_frames}", f.frames()));
            } else if !caps.is_empty() {
                clips.push(Clip { name, features: f, captions: caps });
            }
        };
        for c in spans {
            let (s, e) = ((c.start as f64 * fps) as usize, ((c.end as f64 * fps) as usize).min(features.frames()));
            if s < e {
                let f = Features { dim, data: features.data[s * dim..e * dim].to_vec() };
                push(format!("{name}#{}#{}", c.start, c.end), f, vec![c]);
            }
        }
        push(name, features, whole);
    }
    Ok(Dataset { root: root.to_path_buf(), clips, normalizer, skipped })
}
