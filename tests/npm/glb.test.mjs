// The npm package's glTF export, read by the tools people import it with:
// the Khronos glTF Validator and three.js's GLTFLoader (both from the npm
// registry, installed by `npm ci --prefix tests/browser`).
//   bash scripts/build-web.sh && node --test tests/npm/
import { test } from "node:test";
import assert from "node:assert/strict";
import { readFileSync } from "node:fs";
import { fileURLToPath } from "node:url";
import { join, dirname } from "node:path";
import { loadPackage } from "./package.mjs";
import { createRequire } from "node:module";

const root = join(dirname(fileURLToPath(import.meta.url)), "..", "..");
const model = process.env.SALAD_MODEL || join(root, "build", "model-random");
const deps = join(root, "tests", "browser", "node_modules");
const validator = createRequire(join(deps, "x.js"))("gltf-validator");
const THREE = await import(join(deps, "three", "build", "three.module.js"));
const { GLTFLoader } = await import(join(deps, "three", "examples", "jsm", "loaders", "GLTFLoader.js"));
const { Generator, toGlb } = await loadPackage();

const files = new Map();
for (const n of ["model.json", "vae.safetensors", "denoiser.safetensors", "Mean.npy", "Std.npy", "text-encoder.json", "text-encoder.f16.safetensors", "tokenizer.json"]) {
  files.set(n, new Uint8Array(readFileSync(join(model, n))));
}

const parse = (bytes) =>
  new Promise((resolve, reject) => new GLTFLoader().parse(bytes.slice().buffer, "", resolve, reject));

// Joint positions (frames × 22 × 3) as three.js plays the file's animation.
async function play(bytes, names) {
  const gltf = await parse(bytes);
  assert.equal(gltf.animations.length, 1);
  const bones = names.map((n) => gltf.scene.getObjectByName(n));
  assert.ok(bones.every((b) => b && b.isBone), "every joint is a bone of the skin");
  let skinned = 0;
  gltf.scene.traverse((o) => { if (o.isSkinnedMesh) skinned++; });
  assert.equal(skinned, 1, "one skinned mesh");
  const clip = gltf.animations[0];
  const mixer = new THREE.AnimationMixer(gltf.scene);
  mixer.clipAction(clip).play();
  const frames = Math.round(clip.duration * 20) + 1;
  const out = new Float32Array(frames * 66);
  const v = new THREE.Vector3();
  for (let f = 0; f < frames; f++) {
    mixer.setTime(f / 20);
    gltf.scene.updateMatrixWorld(true);
    bones.forEach((b, j) => { b.getWorldPosition(v); out.set([v.x, v.y, v.z], (f * 22 + j) * 3); });
  }
  return { frames, joints: out };
}

const maxDiff = (a, b) => a.reduce((m, x, i) => Math.max(m, Math.abs(x - b[i])), 0);

test("the glTF export validates and plays in three.js", async () => {
  const g = await Generator.fromFiles(files, { backend: "cpu" });
  const m = await g.generate({ prompt: "a person walks forward", frames: 40, steps: 3, seed: 2 });
  const glb = toGlb(m);
  assert.ok(glb instanceof Uint8Array);
  assert.equal(new TextDecoder().decode(glb.slice(0, 4)), "glTF");

  const report = await validator.validateBytes(glb);
  const { numErrors, numWarnings, messages } = report.issues;
  assert.equal(numErrors, 0, JSON.stringify(messages));
  assert.equal(numWarnings, 0, JSON.stringify(messages));

  // The JSON chunk: its length at byte 12, its text from byte 20.
  const json = JSON.parse(new TextDecoder().decode(glb.slice(20, 20 + new DataView(glb.buffer, glb.byteOffset).getUint32(12, true))));
  const jointNames = json.skins[0].joints.map((i) => json.nodes[i].name);
  assert.equal(jointNames.length, 22);

  const played = await play(glb, jointNames);
  assert.equal(played.frames, 40);
  // The rest pose holds the first frame's bone lengths, so the first frame is exact.
  assert.ok(maxDiff(played.joints.slice(0, 66), m.joints.slice(0, 66)) < 1e-4, "first frame");
  // Later frames keep those lengths: a motion with fixed lengths (the one three.js
  // played) goes through the exporter unchanged.
  const again = await play(toGlb({ fps: 20, frames: 40, joints: played.joints }), jointNames);
  const err = maxDiff(again.joints, played.joints);
  assert.ok(err < 1e-4, `a second export moves joints by ${err} m`);

  assert.throws(() => toGlb({ fps: 0, frames: 40, joints: m.joints }), /fps/);
  assert.throws(() => toGlb({ fps: 20, frames: 1, joints: new Float32Array(66).fill(NaN) }), /NaN|finite/i);
});
