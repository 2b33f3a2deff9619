// A consumer of the npm package as a bundler sees it (tests/npm/bundler.test.mjs
// builds it with Vite): the package's two entries by name, the model beside the page.
import { Generator, toBvh, toGlb } from "salad-web";
import { WorkerGenerator } from "salad-web/worker";

const request = { prompt: "a person walks forward", frames: 40, steps: 2, seed: 1 };
const out = {};
try {
  const g = await Generator.fromUrl("model/", { backend: "cpu", cache: false });
  const m = await g.generate(request);
  out.direct = { frames: m.frames, bvh: toBvh(m).slice(0, 9), glb: toGlb(m).length };
  const steps = [];
  const w = await WorkerGenerator.fromUrl("model/", { backend: "cpu", cache: false });
  const wm = await w.generate(request, (done, total) => steps.push(`${done}/${total}`));
  out.worker = { backend: w.backend, frames: wm.frames, steps, same: wm.joints.length === m.joints.length && wm.joints.every((v, i) => v === m.joints[i]) };
  const c = new AbortController();
  out.aborted = await w.generate({ ...request, steps: 30 }, { onProgress: (d) => { if (d === 2) c.abort(); }, signal: c.signal })
    .then(() => "finished", (e) => e.name);
  out.words = await w.words("a person waves");
  out.badRequest = await w.generate({ prompt: "", frames: 40 }).then(() => "accepted", (e) => e.message);
  out.after = (await w.generate(request)).frames;
  w.terminate();
} catch (e) {
  out.error = String(e && e.stack || e);
}
window.result = out;
document.title = "done";
