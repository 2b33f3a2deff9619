//! One source clip to HumanML3D joints at 20 fps.

use super::retarget::{detect_rig, resample};
use super::sources::SourceClip;
use crate::motion::Pose;

/// HumanML3D's frame rate.
pub const FPS: f64 = 20.0;

/// Read, map onto the 22 joints (metres), trim, and resample to 20 fps.
pub fn convert_clip(clip: &SourceClip) -> Result<Vec<Pose>, String> {
    let m = crate::bvh::read_file(&clip.path)?;
    let rig = detect_rig(&m).map_err(|e| format!("{}: {e}", clip.path.display()))?;
    let fps = clip.fps.unwrap_or(1.0 / m.frame_time);
    let mut joints = rig.map(&m)?;
    let cut = (clip.trim_end * fps).round() as usize;
    joints.truncate(joints.len().saturating_sub(cut));
    if joints.iter().flatten().flatten().any(|v| !v.is_finite()) {
        return Err(format!("{}: positions contain NaN", clip.path.display()));
    }
    Ok(resample(&joints, fps, FPS))
}
