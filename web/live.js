// Live mode's motion buffer (web/app.js): the source of the next window and the join
// of a window onto the buffer. Pure functions of motions ({ fps, frames, joints:
// Float32Array frames × 22 × 3, features: frames × 263, attention }), tested in Node
// (tests/npm/live.test.mjs).

// Frames of a window, of its kept overlap with the one before, and of the buffer at most.
export const LIVE = { window: 196, overlap: 40, keep: 1200 };
// The attention of a motion not generated from one prompt (a capture, a crop, a join).
export const noAttention = () => ({ words: [], parts: [], frames: 0, data: new Float32Array(0) });

// The next window's source: the buffer's last 2 s, then its last pose held (the
// held frames are regenerated; only the kept 2 s are read).
export function liveSource(buf) {
  const { window: n, overlap: o } = LIVE, start = buf.frames - o;
  const joints = new Float32Array(n * 66), features = new Float32Array(n * 263);
  for (let f = 0; f < n; f++) {
    const from = start + Math.min(f, o - 1);
    joints.set(buf.joints.subarray(from * 66, (from + 1) * 66), f * 66);
    features.set(buf.features.subarray(from * 263, (from + 1) * 263), f * 263);
  }
  return { fps: 20, frames: n, joints, features, attention: noAttention() };
}

// Heading (radians about +y) of the hips, left minus right, and the root's ground point.
export function pose(joints, f) {
  const j = (k, c) => joints[f * 66 + k * 3 + c];
  return { yaw: Math.atan2(j(1, 0) - j(2, 0), j(1, 2) - j(2, 2)), x: j(0, 0), z: j(0, 2) };
}

// `next` (generated from origin) turned and moved so its first frame sits on the
// buffer's frame where the overlap began; its frames after the overlap appended.
export function liveJoin(buf, next) {
  const o = LIVE.overlap, a = pose(buf.joints, buf.frames - o), b = pose(next.joints, 0);
  const th = a.yaw - b.yaw, c = Math.cos(th), s = Math.sin(th);
  const added = next.frames - o, frames = buf.frames + added;
  const joints = new Float32Array(frames * 66), features = new Float32Array(frames * 263);
  joints.set(buf.joints.subarray(0, buf.frames * 66));
  features.set(buf.features.subarray(0, buf.frames * 263));
  features.set(next.features.subarray(o * 263), buf.frames * 263);
  for (let i = o * 22; i < next.frames * 22; i++) {
    const [x, y, z] = [next.joints[i * 3] - b.x, next.joints[i * 3 + 1], next.joints[i * 3 + 2] - b.z];
    const k = buf.frames * 22 + (i - o * 22);
    // A rotation by th about +y maps the hips' heading atan2(x, z) to a.yaw.
    joints[k * 3] = c * x + s * z + a.x;
    joints[k * 3 + 1] = y;
    joints[k * 3 + 2] = -s * x + c * z + a.z;
  }
  const drop = Math.max(0, frames - LIVE.keep);
  return {
    motion: { fps: 20, frames: frames - drop, joints: joints.slice(drop * 66), features: features.slice(drop * 263), attention: noAttention() },
    dropped: drop,
  };
}

