// salad-web/worker: the Generator's promise API with the model in a Web Worker
// (worker.js), so generation never blocks the page.
//
//   import { WorkerGenerator } from "salad-web/worker";
//   const g = await WorkerGenerator.fromUrl("/model/", { onProgress: (p) => … });
//   const motion = await g.generate({ prompt, frames: 120 }, { onProgress, signal });
//
// Differences from Generator, all from the thread boundary: words() and reflect()
// return promises, motionFromBvh() is a method here (a function of salad-web there); a progress callback's return value cannot cancel (use an
// AbortSignal or cancel()); results arrive as copies the worker gave up.

export class WorkerGenerator {
  #worker;
  #next = 1;
  #pending = new Map();

  constructor(worker) {
    this.#worker = worker;
    worker.onmessage = ({ data: m }) => {
      const p = this.#pending.get(m.id);
      if (!p) return;
      if (m.type === "progress") p.onStep?.(m.done, m.total);
      else if (m.type === "load-progress") p.onLoad?.(m.progress);
      else {
        this.#pending.delete(m.id);
        if (m.type === "result") p.resolve(m.value);
        else p.reject(Object.assign(new Error(m.message), { name: m.name || "Error" }));
      }
    };
    // A worker that fails to start or dies settles every call in flight.
    const fail = (what) => (e) => {
      const err = new Error(`the model's worker ${what}: ${(e && e.message) || "unknown error"}`);
      for (const p of this.#pending.values()) p.reject(err);
      this.#pending.clear();
    };
    worker.onerror = fail("failed");
    worker.onmessageerror = fail("sent a message that could not be read");
  }

  /** A generator whose model (the bundle at `base`, relative to this page) loads in a new worker. */
  static async fromUrl(base, options = {}) {
    const { onProgress, worker, ...rest } = options;
    if (onProgress !== undefined && typeof onProgress !== "function") throw new Error("option onProgress must be a function");
    const g = new WorkerGenerator(worker || new Worker(new URL("./worker.js", import.meta.url), { type: "module" }));
    const url = new URL(base, globalThis.location ? globalThis.location.href : undefined).href;
    try {
      const info = await g.#call({ type: "load", base: url, options: rest }, { onLoad: onProgress });
      Object.defineProperties(g, {
        backend: { value: info.backend, enumerable: true },
        backendReason: { value: info.backendReason, enumerable: true },
        limits: { value: info.limits, enumerable: true },
      });
      return g;
    } catch (e) {
      g.terminate();
      throw e;
    }
  }

  #call(message, handlers = {}) {
    const id = this.#next++;
    return new Promise((resolve, reject) => {
      this.#pending.set(id, { resolve, reject, ...handlers });
      this.#worker.postMessage({ id, ...message });
    });
  }

  #run(type, request, progress) {
    let onStep, signal;
    if (typeof progress === "function") onStep = progress;
    else if (progress && typeof progress === "object") ({ onProgress: onStep, signal } = progress);
    else if (progress !== undefined && progress !== null) return Promise.reject(new Error("the second argument must be a progress callback (done, total) => void, or { onProgress, signal }"));
    if (signal && signal.aborted) return Promise.reject(Object.assign(new Error("cancelled"), { name: "AbortError" }));
    const id = this.#next;
    const abort = () => this.#worker.postMessage({ type: "abort", target: id });
    signal?.addEventListener("abort", abort, { once: true });
    return this.#call({ type, args: [request], progress: !!onStep }, { onStep })
      .finally(() => signal?.removeEventListener("abort", abort));
  }

  generate(request, progress) { return this.#run("generate", request, progress); }
  generateBatch(requests, progress) { return this.#run("generateBatch", requests, progress); }
  edit(request, progress) { return this.#run("edit", request, progress); }
  inpaint(request, progress) { return this.#run("inpaint", request, progress); }
  timeline(request, progress) { return this.#run("timeline", request, progress); }
  words(prompt) { return this.#call({ type: "words", args: [prompt] }); }
  /** How many workers compute a generation: 2 once the second one has loaded its model (CPU backend, 2+ cores), else 1. */
  workers() { return this.#call({ type: "workers" }); }
  reflect(motion) { return this.#call({ type: "reflect", args: [motion] }); }
  /** A BVH file (bytes or text, any rig the dataset builder reads) as a motion, read in the worker. */
  motionFromBvh(file, name) { return this.#call({ type: "motionFromBvh", args: [file, name] }); }
  /** Stops the running generate/edit/inpaint/timeline after its current step (AbortError). */
  cancel() { this.#worker.postMessage({ type: "cancel" }); }
  /** Ends the worker; calls in flight reject. */
  terminate() {
    this.#worker.terminate();
    for (const p of this.#pending.values()) p.reject(Object.assign(new Error("the worker was terminated"), { name: "AbortError" }));
    this.#pending.clear();
  }
  /** Deletes the cached model files (in the worker's origin, which is the page's). */
  static async clearCache() { return typeof caches !== "undefined" ? caches.delete("salad-model") : false; }
}
