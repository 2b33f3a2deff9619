// The page: controls, the worker that runs the model, two three-d views played in sync,
// the cross-attention heat map linked to the playhead, downloads and share links.
import init, { Renderer, toBvh, toGlb, toJson } from "./pkg/salad.js";

const $ = (id) => document.getElementById(id);
const params = new URLSearchParams(location.search);
const state = { source: null, edited: null, playing: true, t: 0, speed: 1, last: performance.now(), dirty: true, busy: false, ready: false, nextId: 1, pending: new Map() };

// ---- settings <-> URL
const fields = { prompt: "prompt", seconds: "seconds", steps: "steps", guidance: "guidance", seed: "seed" };
for (const [k, id] of Object.entries(fields)) if (params.has(k)) $(id).value = params.get(k);
if (params.get("seed") === "random") { $("randomSeed").checked = true; }
if (params.get("footLock") === "0") { $("footLock").checked = false; }
function settingsToUrl() {
  const p = new URLSearchParams();
  for (const [k, id] of Object.entries(fields)) p.set(k, $(id).value);
  if (!$("footLock").checked) p.set("footLock", "0");
  for (const k of ["backend", "cpu"]) if (params.has(k)) p.set(k, params.get(k));
  history.replaceState(null, "", "?" + p.toString());
}

// ---- status and errors in words
function status(text, error = false) {
  $("status").textContent = text;
  $("status").className = error ? "error" : "";
}
function explain(e) {
  const m = e.message || String(e);
  if (e.name === "AbortError") return "Cancelled.";
  if (/download|fetch|server answered/i.test(m)) return "The model could not be downloaded: " + m + ". The page expects the model files in model/ beside it (run scripts/build-web.sh).";
  if (/corrupt|truncated|manifest/i.test(m)) return "The model files are damaged or do not belong together: " + m + ". Reload the page; if it persists, rebuild web/model.";
  if (/WebGL2/.test(m)) return "This browser cannot show the 3-D view: " + m;
  if (/unreachable|RuntimeError|memory/i.test(m)) return "The model crashed (" + m + "). Reload the page and try a shorter motion.";
  return m.charAt(0).toUpperCase() + m.slice(1) + ".";
}

// ---- the worker
const worker = new Worker(new URL("./worker.js", import.meta.url), { type: "module" });
function call(type, request) {
  const id = state.nextId++;
  return new Promise((resolve, reject) => {
    state.pending.set(id, { resolve, reject });
    worker.postMessage({ type, id, request });
  });
}
worker.onmessage = (ev) => {
  const m = ev.data;
  if (m.type === "progress") {
    if (m.phase === "download") {
      $("progress").value = m.total ? m.loaded / m.total : 0;
      status(`Downloading the model: ${(m.loaded / 1e6).toFixed(1)} of ${(m.total / 1e6).toFixed(1)} MB (${m.file})`);
    } else if (m.phase === "build") {
      status("Preparing the model…");
    } else if (m.phase === "sampling") {
      $("progress").value = m.done / m.total;
      status(`Denoising: step ${m.done} of ${m.total}`);
    }
  } else if (m.type === "ready") {
    state.ready = true;
    $("backend").textContent = `backend: ${m.backend} — ${m.reason}`;
    $("backend").dataset.backend = m.backend;
    status("Ready. Type a prompt and press Generate.");
    $("progress").value = 0;
    setBusy(false);
    if (params.has("prompt")) generate();
  } else if (m.type === "error" && m.id === undefined) {
    status(explain(m), true);
    $("backend").textContent = "the model did not load";
  } else {
    const p = state.pending.get(m.id);
    if (!p) return;
    state.pending.delete(m.id);
    if (m.type === "error") p.reject(Object.assign(new Error(m.message), { name: m.name }));
    else p.resolve(m);
  }
};
worker.onerror = (e) => status("The model worker failed to start: " + (e.message || "unknown error") + ". This browser may not support module workers.", true);

// ---- views
let views = [];
async function setupViews() {
  await init();
  views = ["A", "B"].map((k) => {
    const canvas = $("scene" + k);
    let r = null;
    try { r = new Renderer(canvas); } catch (e) { status(explain(e), true); }
    let drag = null;
    canvas.addEventListener("pointerdown", (e) => { drag = [e.clientX, e.clientY]; canvas.setPointerCapture(e.pointerId); });
    canvas.addEventListener("pointerup", () => (drag = null));
    canvas.addEventListener("pointermove", (e) => {
      if (!drag || !r) return;
      const dx = e.clientX - drag[0], dy = e.clientY - drag[1];
      drag = [e.clientX, e.clientY];
      for (const v of views) v.r && v.r.orbit(-dx * 0.01, dy * 0.01);
      state.dirty = true;
    });
    canvas.addEventListener("wheel", (e) => { e.preventDefault(); for (const v of views) v.r && v.r.zoom(Math.sign(e.deltaY)); state.dirty = true; }, { passive: false });
    return { canvas, r, heat: $("heat" + k), word: $("heatWord" + k), motion: null };
  });
  for (const v of views) v.word.addEventListener("change", () => drawHeat(v));
  requestAnimationFrame(frame);
}

// True when the canvas had to change size (and so must be drawn again).
function resize(canvas) {
  const dpr = Math.min(window.devicePixelRatio || 1, 2);
  const w = Math.round(canvas.clientWidth * dpr), h = Math.round(canvas.clientHeight * dpr);
  if (canvas.width === w && canvas.height === h) return false;
  canvas.width = w; canvas.height = h;
  return true;
}

function frames() { return state.source ? state.source.frames : 0; }

// Draws only when something changed (playback, camera, scrub, size, a new
// motion): a still scene costs nothing, and on a CPU-only machine software
// WebGL would otherwise take the cores the model's worker needs.
function frame(now) {
  const dt = (now - state.last) / 1000;
  state.last = now;
  const n = frames();
  if (n && state.playing) {
    state.t = (state.t + dt * 20 * state.speed) % n;
    $("scrub").value = state.t;
    state.dirty = true;
  }
  const shown = views.filter((v) => v.r && v.canvas.offsetParent !== null);
  for (const v of shown) if (resize(v.canvas)) state.dirty = true;
  if (state.dirty) {
    state.dirty = false;
    $("time").textContent = (state.t / 20).toFixed(1) + " s";
    for (const v of shown) {
      v.r.setFrame(state.t);
      try { v.r.draw(); } catch (e) { console.error(e); }
      drawHeat(v);
    }
  }
  requestAnimationFrame(frame);
}

// The heat map of Figure 3: rows are body parts, columns latent frames, for one word.
function drawHeat(v) {
  const m = v.motion, c = v.heat;
  if (!m) return;
  const a = m.attention, w = a.words.length, P = a.parts.length, T = a.frames;
  const wi = Math.max(0, Math.min(w - 1, Number(v.word.value) || 0));
  const dpr = Math.min(window.devicePixelRatio || 1, 2);
  const W = Math.round(c.clientWidth * dpr), H = Math.round(c.clientHeight * dpr);
  if (c.width !== W || c.height !== H) { c.width = W; c.height = H; }
  const g = c.getContext("2d");
  const labelW = 70 * dpr;
  g.clearRect(0, 0, W, H);
  let max = 1e-12;
  for (let p = 0; p < P; p++) for (let t = 0; t < T; t++) max = Math.max(max, a.data[(p * T + t) * w + wi]);
  const cw = (W - labelW) / T, ch = H / P;
  for (let p = 0; p < P; p++) {
    for (let t = 0; t < T; t++) {
      const x = a.data[(p * T + t) * w + wi] / max;
      g.fillStyle = `rgb(${Math.round(255 * Math.min(1, x * 1.5))},${Math.round(255 * Math.max(0, x * 1.5 - 0.5))},${Math.round(80 + 120 * (1 - x))})`;
      g.fillRect(labelW + t * cw, p * ch, Math.ceil(cw), Math.ceil(ch));
    }
    g.fillStyle = "#333";
    g.font = `${10 * dpr}px system-ui`;
    g.fillText(a.parts[p], 2, p * ch + ch * 0.7);
  }
  const x = labelW + (state.t / 4) * cw;
  g.fillStyle = "#fff";
  g.fillRect(x - dpr, 0, 2 * dpr, H);
}

function show(source, edited) {
  state.source = source;
  state.edited = edited;
  const pairs = [[views[0], source], [views[1], edited]];
  for (const [v, m] of pairs) {
    v.motion = m;
    if (v.r) v.r.setMotion(m);
    v.word.innerHTML = "";
    if (m) m.attention.words.forEach((w, i) => v.word.add(new Option(w, i)));
  }
  $("views").className = edited ? "" : "single";
  $("scrub").max = Math.max(0, source.frames - 1);
  state.t = 0;
  state.dirty = true;
  $("dlBvh").disabled = $("dlGlb").disabled = $("dlJson").disabled = false;
  $("dlEditBvh").disabled = $("dlEditGlb").disabled = $("dlEditJson").disabled = !edited;
  $("editBtn").disabled = false;
}

// ---- requests
function request() {
  if ($("randomSeed").checked) $("seed").value = Math.floor(Math.random() * 2 ** 31);
  const seconds = Number($("seconds").value);
  const frames = Math.round((seconds * 20) / 4) * 4;
  return { prompt: $("prompt").value.trim(), frames, steps: Number($("steps").value), guidance: Number($("guidance").value), seed: Number($("seed").value), foot_lock: $("footLock").checked };
}

function setBusy(b) {
  state.busy = b;
  $("generate").disabled = b || !state.ready;
  $("editBtn").disabled = b || !state.ready || !state.source;
  $("cancel").disabled = !b;
}

async function generate() {
  if (state.busy) return;
  const r = request();
  if (!r.prompt) { status("Type a prompt first, e.g. “a person walks forward”.", true); return; }
  settingsToUrl();
  setBusy(true);
  status("Starting…");
  const t0 = performance.now();
  try {
    const res = await call("generate", r);
    show(res.motion, null);
    $("sourceTitle").textContent = r.prompt;
    status(`Generated ${(res.motion.frames / 20).toFixed(1)} s of motion in ${((performance.now() - t0) / 1000).toFixed(1)} s.`);
    updateWords();
  } catch (e) {
    status(explain(e), e.name !== "AbortError");
  } finally {
    setBusy(false);
    $("progress").value = 0;
  }
}

function editSpec() {
  const kind = $("editKind").value;
  if (kind === "word_swap") return { kind, target: $("swapTarget").value.trim(), source_fraction: Number($("swapTau").value) };
  if (kind === "refine") return { kind, target: $("refineTarget").value.trim() };
  if (kind === "reweight") return { kind, word: $("reweightWord").selectedOptions[0]?.textContent || "", scale: Number($("reweightScale").value) };
  return { kind, mode: $("mirrorMode").value };
}

async function edit() {
  if (state.busy) return;
  const r = { ...request(), edit: editSpec() };
  if ($("randomSeed").checked) r.seed = Number($("seed").value);
  setBusy(true);
  status("Editing…");
  try {
    const res = await call("edit", r);
    show(res.source, res.edited);
    $("sourceTitle").textContent = "Source: " + r.prompt;
    $("editedTitle").textContent = "Edited: " + ({ word_swap: "word swap → " + r.edit.target, refine: "refined → " + r.edit.target, reweight: `“${r.edit.word}” × ${r.edit.scale}`, mirror: "mirrored " + r.edit.mode })[r.edit.kind];
    status("Edited (left: source, right: edit; same seed).");
  } catch (e) {
    status(explain(e), e.name !== "AbortError");
  } finally {
    setBusy(false);
    $("progress").value = 0;
  }
}

async function updateWords() {
  const id = state.nextId++;
  const words = await new Promise((resolve) => {
    const h = (ev) => { if (ev.data.type === "words" && ev.data.id === id) { worker.removeEventListener("message", h); resolve(ev.data.words); } };
    worker.addEventListener("message", h);
    worker.postMessage({ type: "words", id, prompt: $("prompt").value });
  });
  const sel = $("reweightWord");
  sel.innerHTML = "";
  (words || []).forEach((w) => sel.add(new Option(w, w)));
}

function download(name, data, type) {
  const a = document.createElement("a");
  a.href = URL.createObjectURL(new Blob([data], { type }));
  a.download = name;
  document.body.appendChild(a);
  a.click();
  setTimeout(() => { URL.revokeObjectURL(a.href); a.remove(); }, 1000);
}
const slug = () => $("prompt").value.trim().toLowerCase().replace(/[^a-z0-9]+/g, "-").slice(0, 40) || "motion";
function guard(f) { try { f(); } catch (e) { status(explain(e), true); } }

// ---- wiring
$("generate").onclick = generate;
$("editBtn").onclick = edit;
$("cancel").onclick = () => worker.postMessage({ type: "cancel" });
$("play").onclick = () => { state.playing = !state.playing; $("play").textContent = state.playing ? "Pause" : "Play"; };
$("scrub").oninput = () => { state.t = Number($("scrub").value); state.dirty = true; };
$("speed").onchange = () => { state.speed = Number($("speed").value); };
$("editKind").onchange = () => { for (const d of document.querySelectorAll(".edit-kind")) d.hidden = d.dataset.kind !== $("editKind").value; };
$("reweightScale").oninput = () => { $("reweightScaleOut").textContent = $("reweightScale").value; };
$("prompt").addEventListener("change", () => state.ready && updateWords());
$("dlBvh").onclick = () => guard(() => download(slug() + ".bvh", toBvh(state.source), "text/plain"));
$("dlGlb").onclick = () => guard(() => download(slug() + ".glb", toGlb(state.source), "model/gltf-binary"));
$("dlJson").onclick = () => guard(() => download(slug() + ".json", toJson(state.source), "application/json"));
$("dlEditBvh").onclick = () => guard(() => download(slug() + "-edited.bvh", toBvh(state.edited), "text/plain"));
$("dlEditGlb").onclick = () => guard(() => download(slug() + "-edited.glb", toGlb(state.edited), "model/gltf-binary"));
$("dlEditJson").onclick = () => guard(() => download(slug() + "-edited.json", toJson(state.edited), "application/json"));
$("share").onclick = async () => { settingsToUrl(); try { await navigator.clipboard.writeText(location.href); status("Link copied."); } catch { status("Copy this page's address to share: " + location.href); } };
document.addEventListener("keydown", (e) => { if (e.key === "Enter" && (e.ctrlKey || e.metaKey)) generate(); });

setupViews().catch((e) => status(explain(e), true));
worker.postMessage({ type: "load", base: new URL("model/", location.href).href, backend: params.get("backend") || "auto", cpu: params.get("cpu") || "ndarray" });
