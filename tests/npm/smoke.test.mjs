// Node smoke test of the npm package (target/npm, wasm-bindgen's web target):
//   bash scripts/build-web.sh && node --test tests/npm/
// Loads build/model-random from disk and generates a short motion on the CPU backend.
import { test } from "node:test";
import assert from "node:assert/strict";
import { readFileSync } from "node:fs";
import { fileURLToPath } from "node:url";
import { join, dirname } from "node:path";
import { loadPackage } from "./package.mjs";

const root = join(dirname(fileURLToPath(import.meta.url)), "..", "..");
const model = process.env.SALAD_MODEL || join(root, "build", "model-random");
const { Generator, motionFromBvh, toBvh, toJson, toNpy } = await loadPackage();

const files = new Map();
for (const n of ["model.json", "vae.safetensors", "denoiser.safetensors", "Mean.npy", "Std.npy", "text-encoder.json", "text-encoder.f16.safetensors", "tokenizer.json"]) {
  files.set(n, new Uint8Array(readFileSync(join(model, n))));
}

test("generates a short motion on the CPU and exports it", async () => {
  const g = await Generator.fromFiles(files, { backend: "cpu" });
  assert.equal(g.backend, "cpu");
  let steps = 0;
  const m = await g.generate({ prompt: "a person walks forward", frames: 40, steps: 3, seed: 1 }, (done, total) => { steps = done; assert.equal(total, 3); });
  assert.equal(steps, 3);
  assert.equal(m.frames, 40);
  assert.equal(m.fps, 20);
  assert.ok(m.joints instanceof Float32Array);
  assert.equal(m.joints.length, 40 * 22 * 3);
  assert.equal(m.features.length, 40 * 263);
  assert.deepEqual(m.attention.words, ["a", "person", "walks", "forward"]);
  assert.ok(toBvh(m).startsWith("HIERARCHY"));
  assert.equal(JSON.parse(toJson(m)).frames, 40);
  assert.deepEqual([...toNpy(m).slice(1, 6)], [..."NUMPY"].map((c) => c.charCodeAt(0)));
  await assert.rejects(g.generate({ prompt: "a person walks", frames: 41 }), /multiple of 4/);
  // A BVH brought back (here the export of this motion) is a source for inpainting.
  const src = await g.generate({ prompt: "a person walks forward", frames: 60, steps: 2, seed: 3 });
  const back = motionFromBvh(toBvh(src), "walk.bvh");
  assert.equal(back.features.length, back.frames * 263);
  assert.ok(Math.abs(back.frames - 60) <= 1, `${back.frames} frames`);
  const kept = await g.inpaint({ prompt: "a person waves", source: back, keep: { parts: ["lower"] }, steps: 2 });
  assert.equal(kept.frames, Math.floor(back.frames / 4) * 4);
  // The attention edits of a capture go through DDIM inversion: progress counts both passes.
  let last = [0, 0];
  const real = await g.edit({ prompt: "a person walks forward", source: back, steps: 2, edit: { kind: "mirror", mode: "all" } }, (d, t) => { last = [d, t]; });
  assert.deepEqual(last, [4, 4]);
  assert.equal(real.source.frames, Math.floor(back.frames / 4) * 4);
  assert.equal(real.edited.frames, real.source.frames);
  await assert.rejects(g.edit({ prompt: "a person walks", source: back, frames: 40, edit: { kind: "mirror", mode: "all" } }), /not both/);
  assert.throws(() => motionFromBvh("HIERARCHY\nROOT x\n{ nonsense", "bad.bvh"), /bad\.bvh.*line/);
  assert.throws(() => motionFromBvh(42), /bytes/);
  await assert.rejects(Generator.fromFiles(new Map(), { backend: "cpu" }), /missing/);
  const again = await g.generate({ prompt: "a person walks forward", frames: 40, steps: 3, seed: 1 });
  assert.deepEqual(again.joints, m.joints);
  // An AbortSignal stops a run after the step that aborted it.
  const c = new AbortController();
  let done = 0;
  await assert.rejects(
    g.generate({ prompt: "a person walks forward", frames: 40, steps: 10 }, { onProgress: (d) => { done = d; if (d === 2) c.abort(); }, signal: c.signal }),
    { name: "AbortError" },
  );
  assert.equal(done, 2);
  await assert.rejects(g.generate({ prompt: "a person walks", frames: 40 }, { signal: AbortSignal.abort() }), { name: "AbortError" });
});
