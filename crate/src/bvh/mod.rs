//! Motion files: BVH reading (plain or gzip) with forward kinematics to
//! global joint positions, and writing a 22-joint motion as BVH or glTF.
//!
//! `parse` reads the text; this module adds the channel-order-aware forward
//! kinematics and an exporter that solves joint rotations from positions.

mod glb;
pub mod parse;
mod write;

pub use glb::write_glb;
pub use write::{write_bvh, ExportError, BVH_UNITS_PER_METRE};

use crate::motion::quat::*;
use std::io::Read;
use std::path::{Path, PathBuf};

/// Why a BVH file could not be read; the syntax errors carry their line.
#[derive(Debug, thiserror::Error)]
pub enum BvhError {
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    /// A read error of a file, with its path (`read_file`).
    #[error("{}: {source}", path.display())]
    InFile { path: PathBuf, source: Box<BvhError> },
    #[error("bad gzip data: {0}")]
    Gzip(std::io::Error),
    #[error("malformed BVH: not UTF-8 text ({0})")]
    NotUtf8(std::str::Utf8Error),
    #[error("malformed BVH: line {line}: {message}")]
    Syntax { line: usize, message: String },
    #[error("malformed BVH: no frames")]
    NoFrames,
    #[error("malformed BVH: frame {frame} has {found} values, expected {expected}")]
    FrameLength { frame: usize, found: usize, expected: usize },
    #[error("frame {frame}: non-finite value for joint {joint}")]
    NotFinite { frame: usize, joint: String },
}

/// A BVH file read into a joint tree and per-frame global positions, in the
/// file's own units. End sites are extra leaf nodes named `<joint>/End`.
#[derive(Debug, Clone)]
pub struct BvhMotion {
    pub names: Vec<String>,
    pub parents: Vec<Option<usize>>,
    /// Seconds per frame, as the header says.
    pub frame_time: f64,
    /// [frame][node] global positions.
    pub positions: Vec<Vec<Vec3>>,
}

impl BvhMotion {
    pub fn frames(&self) -> usize {
        self.positions.len()
    }
    pub fn node(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }
}

/// Read a BVH file; `.gz` content is recognised by its magic bytes.
pub fn read_file(path: &Path) -> Result<BvhMotion, BvhError> {
    let bytes = std::fs::read(path).map_err(|source| BvhError::Io { path: path.into(), source })?;
    read_bytes(&bytes).map_err(|e| BvhError::InFile { path: path.into(), source: Box::new(e) })
}

/// The bytes of a file that may be gzip-compressed, recognised by its magic bytes
/// (the shared data's motion files are `*.gz`; uploads may be either).
pub fn gunzip_if_compressed(bytes: &[u8]) -> Result<std::borrow::Cow<'_, [u8]>, BvhError> {
    if !bytes.starts_with(&[0x1f, 0x8b]) {
        return Ok(std::borrow::Cow::Borrowed(bytes));
    }
    let mut out = Vec::new();
    flate2::read::GzDecoder::new(bytes).read_to_end(&mut out).map_err(BvhError::Gzip)?;
    Ok(std::borrow::Cow::Owned(out))
}

pub fn read_bytes(bytes: &[u8]) -> Result<BvhMotion, BvhError> {
    let text = gunzip_if_compressed(bytes)?;
    let text = std::str::from_utf8(&text).map_err(BvhError::NotUtf8)?;
    forward_kinematics(&parse::parse(text)?)
}

/// Global positions of every joint and end site in every frame. A joint's
/// position channels replace its OFFSET (as in the Bandai Namco files);
/// rotation channels compose in the order listed (first = outermost).
fn forward_kinematics(bvh: &parse::Parsed) -> Result<BvhMotion, BvhError> {
    let joints = &bvh.joints;
    let num_channels: usize = joints.iter().map(|j| j.channels.len()).sum();
    let mut names = Vec::new();
    let mut parents = Vec::new();
    // For every node: its source joint (None for end sites) and static offset.
    let mut source: Vec<Option<usize>> = Vec::new();
    let mut offsets = Vec::new();
    let mut node_of_joint = vec![0usize; joints.len()];
    // Where each joint's channels start in a frame's row.
    let mut first_channel = Vec::with_capacity(joints.len());
    let mut c = 0;
    for (i, j) in joints.iter().enumerate() {
        node_of_joint[i] = names.len();
        first_channel.push(c);
        c += j.channels.len();
        names.push(j.name.clone());
        parents.push(j.parent.map(|p| node_of_joint[p]));
        source.push(Some(i));
        offsets.push(j.offset);
        if let Some(e) = j.end {
            names.push(format!("{}/End", j.name));
            parents.push(Some(node_of_joint[i]));
            source.push(None);
            offsets.push(e);
        }
    }
    let frames = &bvh.frames;
    if frames.is_empty() {
        return Err(BvhError::NoFrames);
    }
    let frame_time = bvh.frame_time;
    let mut positions = Vec::with_capacity(frames.len());
    for (f, frame) in frames.iter().enumerate() {
        if frame.len() != num_channels {
            return Err(BvhError::FrameLength { frame: f, found: frame.len(), expected: num_channels });
        }
        let mut rot = vec![IDENTITY; names.len()];
        let mut pos = vec![[0.0; 3]; names.len()];
        for n in 0..names.len() {
            let mut t = offsets[n];
            let mut q = IDENTITY;
            if let Some(j) = source[n] {
                let mut moved = [false; 3];
                for (k, ch) in joints[j].channels.iter().enumerate() {
                    let v = frame[first_channel[j] + k] as f64;
                    if !v.is_finite() {
                        return Err(BvhError::NotFinite { frame: f, joint: names[n].clone() });
                    }
                    match (ch.rotation, ch.axis) {
                        (true, a) => {
                            let mut axis = [0.0; 3];
                            axis[a] = 1.0;
                            q = qmul(q, from_axis_angle(axis, v.to_radians()));
                        }
                        (false, a) => {
                            if !moved[a] {
                                moved[a] = true;
                                t[a] = 0.0;
                            }
                            t[a] += v;
                        }
                    }
                }
            }
            match parents[n] {
                None => {
                    pos[n] = t;
                    rot[n] = q;
                }
                Some(p) => {
                    pos[n] = add(pos[p], qrot(rot[p], t));
                    rot[n] = qmul(rot[p], q);
                }
            }
        }
        positions.push(pos);
    }
    Ok(BvhMotion { names, parents, frame_time, positions })
}

#[cfg(test)]
mod tests {
    use super::*;

    const TWO_JOINTS: &str = "HIERARCHY\nROOT hip\n{\n  OFFSET 0 0 0\n  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n  JOINT knee\n  {\n    OFFSET 0 -10 0\n    CHANNELS 3 Zrotation Xrotation Yrotation\n    End Site\n    {\n      OFFSET 0 -5 0\n    }\n  }\n}\nMOTION\nFrames: 2\nFrame Time: 0.05\n1 2 3 0 0 0 0 0 0\n0 0 0 90 0 0 0 0 90\n";

    #[test]
    fn forward_kinematics_by_hand() {
        let m = read_bytes(TWO_JOINTS.as_bytes()).unwrap();
        assert_eq!(m.names, vec!["hip", "knee", "knee/End"]);
        assert_eq!(m.frames(), 2);
        let close = |a: Vec3, b: Vec3| norm(sub(a, b)) < 1e-9;
        assert!(close(m.positions[0][0], [1.0, 2.0, 3.0]));
        assert!(close(m.positions[0][2], [1.0, -13.0, 3.0]));
        // Root turned 90° about Z: -Y maps to +X. The knee's Y twist does not move its end.
        assert!(close(m.positions[1][1], [10.0, 0.0, 0.0]));
        assert!(close(m.positions[1][2], [15.0, 0.0, 0.0]));
        assert!((m.frame_time - 0.05).abs() < 1e-9);
    }

    #[test]
    fn malformed_files_are_errors() {
        assert!(read_bytes(b"not a bvh").is_err());
        let short = TWO_JOINTS.replace("0 0 0 90 0 0 0 0 90", "0 0 0 90");
        assert!(read_bytes(short.as_bytes()).is_err());
        assert!(read_bytes(&[0x1f, 0x8b, 1, 2, 3]).is_err());
    }
}
