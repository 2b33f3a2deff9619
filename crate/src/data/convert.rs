//! One source clip to HumanML3D joints at 20 fps.

use super::retarget::{detect_rig, resample};
use super::sources::SourceClip;
use super::DataError;
use crate::motion::quat::{norm, sub};
use crate::motion::Pose;

/// HumanML3D's frame rate.
pub const FPS: f64 = 20.0;

/// Read, map onto the 22 joints (metres), trim, and resample to 20 fps.
pub fn convert_clip(clip: &SourceClip) -> Result<Vec<Pose>, DataError> {
    let m = match &clip.asf {
        None => crate::bvh::read_file(&clip.path)?,
        Some(asf) => super::amc::read_files(
            asf,
            &clip.path,
            clip.fps.ok_or_else(|| DataError::invalid(&clip.path, "an AMC motion needs its frame rate"))?,
        )?,
    };
    convert_motion(&m, &clip.path, clip.fps, clip.trim_end)
}

/// A read motion (`path` names it in errors) mapped onto the 22 joints, its
/// leading rest frames and `trim_end` seconds dropped, resampled from `fps`
/// (None: the file's frame time) to 20 fps.
fn convert_motion(
    m: &crate::bvh::BvhMotion,
    path: &std::path::Path,
    fps: Option<f64>,
    trim_end: f64,
) -> Result<Vec<Pose>, DataError> {
    let rig_error = |source| DataError::Rig { path: path.to_path_buf(), source };
    let rig = detect_rig(m).map_err(rig_error)?;
    let fps = fps.unwrap_or(1.0 / m.frame_time);
    let mut joints = rig.map(m).map_err(rig_error)?;
    joints.drain(..leading_rest_frames(&joints));
    let cut = (trim_end * fps).round() as usize;
    joints.truncate(joints.len().saturating_sub(cut));
    if joints.iter().flatten().flatten().any(|v| !v.is_finite()) {
        return Err(DataError::invalid(path, "positions contain NaN"));
    }
    Ok(resample(&joints, fps, FPS))
}

/// HumanML3D joints at 20 fps of a BVH file a user brings, of any rig the
/// dataset builder reads (not canonicalised).
pub fn user_bvh_joints(path: &std::path::Path) -> Result<Vec<Pose>, DataError> {
    convert_motion(&crate::bvh::read_file(path)?, path, None, 0.0)
}

/// HumanML3D features (RAW, 263 channels) of a BVH file's bytes (plain or
/// gzip, any rig the dataset builder reads; `name` names it in errors):
/// retargeted, resampled to 20 fps, canonicalised. What the browser reads.
pub fn bvh_bytes_features(bytes: &[u8], name: &str) -> Result<crate::motion::Features, DataError> {
    let path = std::path::Path::new(name);
    let m = crate::bvh::read_bytes(bytes)
        .map_err(|source| crate::bvh::BvhError::InFile { path: path.into(), source: Box::new(source) })?;
    features_of(&convert_motion(&m, path, None, 0.0)?, path)
}

fn features_of(joints: &[Pose], path: &std::path::Path) -> Result<crate::motion::Features, DataError> {
    if joints.len() < 2 {
        return Err(DataError::invalid(path, format!("{} frame(s) at 20 fps: too short a motion", joints.len())));
    }
    let (features, _) =
        crate::motion::features::process_file(&crate::HUMANML3D, joints, crate::motion::features::FEET_THRESHOLD)
            .map_err(|source| DataError::Motion { path: path.into(), source })?;
    Ok(features)
}

/// HumanML3D features (RAW, 263 channels) of a motion file a user brings: a BVH
/// of any rig the dataset builder reads (retargeted, resampled to 20 fps,
/// canonicalised), or a `.npy` of features as `salad generate` writes them.
pub fn motion_file_features(path: &std::path::Path) -> Result<crate::motion::Features, DataError> {
    let name = path.file_name().and_then(|e| e.to_str()).unwrap_or("").to_lowercase();
    let ext = if name.ends_with(".bvh.gz") { Some("bvh") } else { name.rsplit_once('.').map(|(_, e)| e) };
    match ext {
        Some("npy") => {
            let a = super::npy::read(path)?;
            match a.shape[..] {
                [_, 263] => Ok(crate::motion::Features { dim: 263, data: a.data }),
                _ => Err(DataError::invalid(path, format!("features must be frames × 263, got {:?}", a.shape))),
            }
        }
        Some("bvh") => features_of(&user_bvh_joints(path)?, path),
        _ => {
            Err(DataError::invalid(path, "a source motion must be a .bvh (or .bvh.gz) or a .npy of HumanML3D features"))
        }
    }
}

/// A joint moving this far (metres) in one source frame is not motion capture.
const JUMP: f64 = 0.1;

/// Leading frames that jump to the next one: a rest pose stored before the
/// motion (cmu-mocap's ASF takes 74_04 and 75_xx begin with every rotation
/// at zero, one frame before the take; 74_04 turns 180° there, and its
/// features then reach 166 σ, which the VAE encodes to a posterior
/// thousands of σ out). A jump is a joint moving more than `JUMP` in a frame
/// and more than 5× as far as in the frame after; at most 3 are dropped.
pub fn leading_rest_frames(joints: &[Pose]) -> usize {
    let step = |t: usize| joints[t].iter().zip(&joints[t + 1]).map(|(a, b)| norm(sub(*b, *a))).fold(0.0, f64::max);
    let mut n = 0;
    while n < 3 && n + 2 < joints.len() && step(n) > JUMP && step(n) > 5.0 * step(n + 1) {
        n += 1;
    }
    n
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_rest_pose_before_the_motion_is_dropped_and_motion_is_kept() {
        // A walk: the root moves 2 cm a frame, the feet swing 3 cm.
        let walk: Vec<Pose> = (0..20)
            .map(|t| {
                (0..22)
                    .map(|j| [0.02 * t as f64, j as f64 * 0.1, if j % 2 == 0 { 0.03 * (t % 4) as f64 } else { 0.0 }])
                    .collect()
            })
            .collect();
        assert_eq!(leading_rest_frames(&walk), 0);
        // The same take behind a rest pose turned 180° about y.
        let mut take = vec![walk[0].iter().map(|p| [-p[0], p[1], -p[2] + 0.3]).collect::<Pose>()];
        take.extend(walk.iter().cloned());
        assert_eq!(leading_rest_frames(&take), 1);
        // A fast start (a dash, 12 cm a frame from the first frame on) is motion.
        let dash: Vec<Pose> =
            (0..20).map(|t| (0..22).map(|j| [0.12 * t as f64, j as f64 * 0.1, 0.0]).collect()).collect();
        assert_eq!(leading_rest_frames(&dash), 0);
        assert_eq!(leading_rest_frames(&take[..2]), 0, "too short to judge");
    }
}
