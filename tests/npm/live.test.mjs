// The page's live mode joins windows in web/live.js: a window generated from the
// origin is turned and moved onto the buffer where their overlap began.
import { test } from "node:test";
import assert from "node:assert/strict";
import { LIVE, liveSource, liveJoin, pose } from "../../web/live.js";

// A made-up motion along a curve: joint k sits at a fixed offset in the body's frame
// (hips ±0.1 m across), the body turning as it goes; features are numbered by frame.
function curve(frames, turn = 0.01) {
  const joints = new Float32Array(frames * 66), features = new Float32Array(frames * 263);
  let x = 0.3, z = -0.2, yaw = 0.4;
  for (let f = 0; f < frames; f++) {
    yaw += turn;
    x += 0.05 * Math.sin(yaw);
    z += 0.05 * Math.cos(yaw);
    for (let k = 0; k < 22; k++) {
      // Across (+ to the body's left, the hips' left-minus-right direction) and along.
      const across = k === 1 ? 0.1 : k === 2 ? -0.1 : 0.02 * Math.sin(k + f * 0.1), along = 0.03 * Math.cos(k);
      joints[f * 66 + k * 3] = x + across * Math.sin(yaw + Math.PI / 2) * -1 + along * Math.sin(yaw);
      joints[f * 66 + k * 3 + 1] = 0.9 + 0.01 * k;
      joints[f * 66 + k * 3 + 2] = z + across * Math.cos(yaw + Math.PI / 2) * -1 + along * Math.cos(yaw);
    }
    features.fill(f, f * 263, (f + 1) * 263);
  }
  return { fps: 20, frames, joints, features, attention: { words: [], parts: [], frames: 0, data: new Float32Array(0) } };
}

// Frames [from, to) of `m`, moved so frame `from`'s root is at the origin and turned by `by`.
function fromOrigin(m, from, to, by) {
  const n = to - from, joints = new Float32Array(n * 66);
  const x0 = m.joints[from * 66], z0 = m.joints[from * 66 + 2], c = Math.cos(by), s = Math.sin(by);
  for (let i = 0; i < n * 22; i++) {
    const [x, y, z] = [m.joints[(from * 22 + i) * 3] - x0, m.joints[(from * 22 + i) * 3 + 1], m.joints[(from * 22 + i) * 3 + 2] - z0];
    joints.set([c * x + s * z, y, -s * x + c * z], i * 3);
  }
  return { ...m, frames: n, joints, features: m.features.slice(from * 263, to * 263) };
}

test("a window generated from the origin joins the buffer where its overlap began", () => {
  const whole = curve(LIVE.window + (LIVE.window - LIVE.overlap));
  const buf = { ...whole, frames: LIVE.window, joints: whole.joints.slice(0, LIVE.window * 66), features: whole.features.slice(0, LIVE.window * 263) };
  for (const by of [0, 1.3, -2.9]) {
    const next = fromOrigin(whole, LIVE.window - LIVE.overlap, whole.frames, by);
    const { motion, dropped } = liveJoin(buf, next);
    assert.equal(dropped, 0);
    assert.equal(motion.frames, whole.frames);
    const worst = motion.joints.reduce((w, v, i) => Math.max(w, Math.abs(v - whole.joints[i])), 0);
    assert.ok(worst < 1e-4, `joined joints ${worst} m from the whole motion (turned by ${by})`);
    assert.deepEqual([...motion.features], [...whole.features], "features are appended as they are");
  }
  // The hips' heading is what the join turns by: the body faces the same way across the seam.
  const { motion } = liveJoin(buf, fromOrigin(whole, LIVE.window - LIVE.overlap, whole.frames, 0.7));
  const a = pose(motion.joints, LIVE.window - 1).yaw, b = pose(motion.joints, LIVE.window).yaw;
  assert.ok(Math.abs(a - b) < 0.02, `heading ${a} then ${b}`);
});

test("the next window's source is the buffer's last 2 s, then its last pose held", () => {
  const buf = curve(300);
  const src = liveSource(buf);
  assert.equal(src.frames, LIVE.window);
  assert.equal(src.joints.length, LIVE.window * 66);
  for (const f of [0, LIVE.overlap - 1, LIVE.overlap, LIVE.window - 1]) {
    const from = 300 - LIVE.overlap + Math.min(f, LIVE.overlap - 1);
    assert.deepEqual([...src.joints.subarray(f * 66, f * 66 + 66)], [...buf.joints.subarray(from * 66, from * 66 + 66)], `frame ${f}`);
    assert.equal(src.features[f * 263], from);
  }
});

test("the buffer keeps its last frames only", () => {
  const keep = LIVE.keep;
  LIVE.keep = 300;
  try {
    const whole = curve(LIVE.window + 156);
    const buf = { ...whole, frames: LIVE.window, joints: whole.joints.slice(0, LIVE.window * 66), features: whole.features.slice(0, LIVE.window * 263) };
    const { motion, dropped } = liveJoin(buf, fromOrigin(whole, LIVE.window - LIVE.overlap, whole.frames, 0));
    assert.equal(dropped, whole.frames - 300);
    assert.equal(motion.frames, 300);
    assert.equal(motion.features[0], dropped, "the first frame kept is the one after those dropped");
    assert.ok(Math.abs(motion.joints[299 * 66] - whole.joints[(whole.frames - 1) * 66]) < 1e-4);
  } finally {
    LIVE.keep = keep;
  }
});
