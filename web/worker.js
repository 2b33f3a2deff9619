// The model in a Web Worker, so the page never freezes. Messages in:
//   {type:"load", base, backend, cpu} | {type:"generate", id, request} | {type:"edit", id, request} | {type:"cancel"} | {type:"words", id, prompt}
// Messages out:
//   {type:"progress", phase, done, total, file} | {type:"ready", backend, reason, limits, description}
//   {type:"result", id, motion | source, edited} | {type:"error", id, message, name}
import init, { Generator } from "./pkg/salad.js";

let generator = null;
const post = (m, transfer) => self.postMessage(m, transfer || []);

function motionTransfer(m) {
  return [m.joints.buffer, m.features.buffer, m.attention.data.buffer];
}

function fail(id, e) {
  post({ type: "error", id, name: e && e.name, message: (e && e.message) || String(e) });
}

self.onmessage = async (ev) => {
  const msg = ev.data;
  try {
    if (msg.type === "load") {
      await init();
      generator = await Generator.fromUrl(msg.base, {
        backend: msg.backend || "auto",
        cpu: msg.cpu || "ndarray",
        onProgress: (p) => post({ type: "progress", ...p }),
      });
      post({ type: "ready", backend: generator.backend, reason: generator.backendReason, limits: generator.limits });
    } else if (msg.type === "cancel") {
      if (generator) generator.cancel();
    } else if (msg.type === "words") {
      post({ type: "words", id: msg.id, words: generator.words(msg.prompt) });
    } else if (msg.type === "generate") {
      const m = await generator.generate(msg.request, (done, total) => {
        post({ type: "progress", phase: "sampling", done, total });
      });
      post({ type: "result", id: msg.id, motion: m }, motionTransfer(m));
    } else if (msg.type === "edit") {
      const r = await generator.edit(msg.request, (done, total) => {
        post({ type: "progress", phase: "sampling", done, total });
      });
      post({ type: "result", id: msg.id, source: r.source, edited: r.edited }, [...motionTransfer(r.source), ...motionTransfer(r.edited)]);
    }
  } catch (e) {
    fail(msg.id, e);
  }
};
