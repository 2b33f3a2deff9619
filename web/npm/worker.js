// The worker half of salad-web/worker: one Generator in a module Worker, driven by
// the messages of WorkerGenerator (worker-client.js), so the page's thread never
// runs the model. Messages in: { id, type: "load", base, options } | { id, type:
// "generate" | "generateBatch" | "edit" | "inpaint" | "timeline", args: [request], progress } |
// { id, type: "words" | "reflect" | "unconditional" | "motionFromBvh", args } | { id, type: "workers" } |
// { type: "abort", target } | { type: "cancel" } | { id, type: "clearCache" }. Out: { id, type: "progress", done, total } |
// { id, type: "load-progress", progress } | { id, type: "result", value } | { id, type: "error", name, message }.
import init, { Generator, motionFromBvh } from "./salad.js";
const ready = init();

let generator = null;
let helper = null;
const runs = new Map();

// A second worker (this same script) with its own copy of the model: it computes
// the unconditional half of each guided step while this one computes the
// conditional half, so generation uses two cores. Resolves to the helper, or to
// null on any failure (generation then runs here alone); never rejects.
function startHelper(base, options) {
  const w = new Worker(new URL(import.meta.url), { type: "module" });
  const pending = new Map();
  let next = 1;
  const drop = (why) => {
    for (const p of pending.values()) p.reject(new Error("the second worker " + why));
    pending.clear();
    helper = null;
    w.terminate();
  };
  w.onmessage = ({ data: r }) => {
    const p = pending.get(r.id);
    if (!p || r.type === "load-progress") return;
    pending.delete(r.id);
    if (r.type === "result") p.resolve(r.value);
    else p.reject(Object.assign(new Error(r.message), { name: r.name }));
  };
  w.onerror = (e) => { e.preventDefault(); drop("failed: " + (e.message || "unknown error")); };
  const call = (type, extra, transfer = []) => new Promise((resolve, reject) => {
    const id = next++;
    pending.set(id, { resolve, reject });
    w.postMessage({ id, type, ...extra }, transfer);
  });
  return call("load", { base, options: { ...options, workers: 1 } }).then(
    () => (helper = { call, drop }),
    (e) => { console.warn("generating on one core:", e.message); drop("did not load"); return null; },
  );
}
let helperLoading = null;

// Whether this folder's bundle is in the Cache API already (a second visit): then the
// second worker reads it at the same time as this one instead of downloading it twice.
async function cached(base) {
  try { return typeof caches !== "undefined" && !!(await caches.match(new URL("model.json", base).href)); } catch { return false; }
}

// The typed arrays of a result move to the page instead of being copied.
function transfers(v) {
  const motions = Array.isArray(v) ? v : v && v.joints ? [v] : v && v.source ? [v.source, v.edited] : [];
  return motions.flatMap((m) => [m.joints.buffer, m.features.buffer, m.attention.data.buffer]);
}

self.onmessage = async ({ data: m }) => {
  const reply = (x, t = []) => self.postMessage({ id: m.id, ...x }, t);
  try {
    await ready;
    if (m.type === "abort") return runs.get(m.target)?.abort();
    if (m.type === "cancel") return generator?.cancel();
    if (m.type === "clearCache") return reply({ type: "result", value: await Generator.clearCache() });
    if (m.type === "load") {
      const onProgress = (progress) => self.postMessage({ id: m.id, type: "load-progress", progress });
      const { workers, ...options } = m.options || {};
      const cores = (globalThis.navigator && navigator.hardwareConcurrency) || 1;
      // Two workers for the CPU backend on two or more cores (WebGPU has one device).
      const wanted = workers === undefined ? cores > 1 && options.backend !== "webgpu" : workers === 2;
      if (wanted && options.cache !== false && (await cached(m.base))) helperLoading = startHelper(m.base, options);
      // A first visit: the files are in the cache once the build begins, so the second
      // worker reads them there while this one builds.
      const progress = (p) => {
        if (wanted && !helperLoading && options.cache !== false && p.phase === "build" && p.backend === "cpu") {
          helperLoading = startHelper(m.base, options);
        }
        onProgress(p);
      };
      try {
        generator = await Generator.fromUrl(m.base, { ...options, onProgress: progress });
      } catch (e) {
        helperLoading?.then((h) => h && h.drop("is not needed"));
        helperLoading = null;
        throw e;
      }
      if (generator.backend !== "cpu") {
        helperLoading?.then((h) => h && h.drop("is not needed on WebGPU"));
        helperLoading = null;
      }
      else if (wanted && !helperLoading) helperLoading = startHelper(m.base, options);
      return reply({ type: "result", value: { backend: generator.backend, backendReason: generator.backendReason, limits: generator.limits } });
    }
    if (m.type === "motionFromBvh") {
      const v = motionFromBvh(...m.args);
      return reply({ type: "result", value: v }, transfers(v));
    }
    if (!generator) throw new Error("the model is not loaded yet");
    if (m.type === "unconditional") {
      const v = await generator.unconditionalVelocity(...m.args);
      return reply({ type: "result", value: v }, [v.buffer]);
    }
    if (m.type === "workers") return reply({ type: "result", value: helperLoading && (await helperLoading) ? 2 : 1 });
    if (m.type === "words") return reply({ type: "result", value: generator.words(...m.args) });
    if (m.type === "reflect") {
      const v = generator.reflect(...m.args);
      return reply({ type: "result", value: v }, transfers(v));
    }
    if (!["generate", "generateBatch", "edit", "inpaint", "timeline"].includes(m.type)) throw new Error(`the worker has no call ${m.type}`);
    const c = new AbortController();
    runs.set(m.id, c);
    try {
      const onProgress = m.progress ? (done, total) => { self.postMessage({ id: m.id, type: "progress", done, total }); } : undefined;
      const opts = { onProgress, signal: c.signal };
      // A second worker still loading (it read the cache beside this one) is waited for.
      // Edits stay here alone: their attention control spans both branches.
      const plain = m.type !== "edit";
      const h = plain && helperLoading
        ? await Promise.race([helperLoading, new Promise((r) => setTimeout(() => r(null), 15000))]) : null;
      if (h && helper === h) {
        opts.unconditional = (z, dims, t, frames) => h.call("unconditional", { args: [z, dims, t, frames] }, [z.buffer]);
      }
      let v;
      try {
        v = await generator[m.type](m.args[0], opts);
      } catch (e) {
        // The second worker failed mid-run: it is dropped, and the run starts again here alone.
        if (!opts.unconditional || helper || e.name === "AbortError") throw e;
        console.warn("generating on one core:", e.message);
        helperLoading = null;
        v = await generator[m.type](m.args[0], { onProgress, signal: c.signal });
      }
      reply({ type: "result", value: v }, transfers(v));
    } finally {
      runs.delete(m.id);
    }
  } catch (e) {
    reply({ type: "error", name: e && e.name, message: (e && e.message) || String(e) });
  }
};
