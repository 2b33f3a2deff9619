// A consumer of the npm package that uses every call, compiled by tests/npm/types.test.mjs
// with `tsc --noEmit --strict` against the package's own .d.ts: the types are what the
// package exports, and a change to either that breaks a user's code fails the test.
import {
  Generator, Renderer, motionFromBvh, toBvh, toGlb, toJson, toNpy,
  type EditRequest, type EditResult, type GenerateRequest, type GeneratorOptions, type InpaintRequest,
  type Limits, type LoadProgress, type Motion, type RunOptions, type TimelineRequest,
} from "salad-web";
import { WorkerGenerator, type WorkerGeneratorOptions } from "salad-web/worker";

export async function everyCall(files: Map<string, Uint8Array>, canvas: HTMLCanvasElement): Promise<string[]> {
  const options: GeneratorOptions = {
    backend: "auto", cpu: "flex", cache: true,
    onProgress: (p: LoadProgress) => console.log(p.phase, p.file, p.loaded, p.total, p.cached),
  };
  const g: Generator = await Generator.fromUrl("/model/", options);
  const local: Generator = await Generator.fromFiles(files, { backend: "cpu" });
  const cleared: boolean = await Generator.clearCache();
  const backend: string = g.backend + g.backendReason;
  const limits: Limits = g.limits;
  const words: string[] = g.words("a person waves");

  const request: GenerateRequest = { prompt: "a person walks", frames: limits.min_frames, steps: 10, guidance: 5.5, seed: 1, foot_lock: true };
  const motion: Motion = await g.generate(request, (done: number, total: number) => done < total);
  const four: Motion[] = await g.generateBatch([0, 1, 2, 3].map((seed) => ({ ...request, seed })), { onProgress: () => true });
  const controller = new AbortController();
  const run: RunOptions = { onProgress: (done) => { if (done > 3) controller.abort(); }, signal: controller.signal };
  const aborted: Motion | null = await g.generate(request, run).catch(() => null);
  const edit: EditRequest = { ...request, edit: { kind: "word_swap", target: "a person runs", source_fraction: 0.2 }, self_attn_fraction: 0.2 };
  const { source, edited }: EditResult = await g.edit(edit);
  await g.edit({ ...request, edit: { kind: "refine", target: "a person walks slowly" } });
  await g.edit({ ...request, edit: { kind: "reweight", word: "walks", scale: 2 } });
  await g.edit({ ...request, edit: { kind: "mirror", mode: "upper" } }, { signal: AbortSignal.timeout(60_000) });
  const inpaint: InpaintRequest = { prompt: "a person waves", source: motion, keep: { frames: [[0, 20]], parts: ["legs", "root"], blend: 1 } };
  const inpainted: Motion = await g.inpaint(inpaint);
  const timeline: TimelineRequest = { segments: [{ prompt: "a person walks", start: 0, end: 6 }, { prompt: "a person sits", start: 6, end: 10 }], seed: 2 };
  const long: Motion = await g.timeline(timeline, { onProgress: () => true });
  const mirrored: Motion = g.reflect(motion);
  const capture: Motion = motionFromBvh(toBvh(motion), "walk.bvh");
  const fromBytes: Motion = motionFromBvh(new Uint8Array(8));
  await g.inpaint({ prompt: "a person waves", source: capture, keep: { parts: ["lower"] } });
  const real: EditResult = await g.edit({ prompt: "a person walks", source: capture, steps: 20, edit: { kind: "mirror", mode: "all" } });
  g.cancel();

  const joints: Float32Array = motion.joints;
  const heat: number = motion.attention.data[0] + motion.attention.frames + motion.fps + motion.frames + motion.features.length;
  const bvh: string = toBvh(edited);
  const glb: Uint8Array = toGlb(source);
  const npy: Uint8Array = toNpy(inpainted, "joints");
  const json: string = toJson(long);

  const r = new Renderer(canvas);
  r.setMotion(mirrored);
  r.setFrame(1.5);
  r.orbit(0.1, 0);
  r.zoom(1);
  const picked: number | undefined = r.pick(10, 10, 30);
  r.draw();
  local.free();

  const wopts: WorkerGeneratorOptions = { backend: "cpu", cache: false, onProgress: (p) => console.log(p.loaded) };
  const w: WorkerGenerator = await WorkerGenerator.fromUrl("/model/", wopts);
  const wm: Motion = await w.generate(request, { onProgress: (d, t) => console.log(d / t), signal: controller.signal });
  const wfour: Motion[] = await w.generateBatch([request, { ...request, seed: 2 }]);
  const we: EditResult = await w.edit(edit, (done) => console.log(done));
  const wi: Motion = await w.inpaint(inpaint);
  const wt: Motion = await w.timeline(timeline);
  const wr: Motion = await w.reflect(wm);
  const wbvh: Motion = await w.motionFromBvh(new ArrayBuffer(8), "x.bvh");
  const ww: string[] = await w.words("a person waves");
  const wb: string = w.backend + w.backendReason + w.limits.max_frames;
  w.cancel();
  w.terminate();
  const wc: boolean = await WorkerGenerator.clearCache();
  console.log(picked, real.edited.frames, fromBytes.frames, wbvh.frames, four.length, wfour.length, we.edited.frames, wi.frames, wt.frames, wr.frames, ww.length, wb, wc);
  return [backend, String(cleared), ...words, bvh, json, String(glb.length + npy.length + joints.length + heat), String(aborted)];
}
