// The page: controls, the worker that runs the model, two three-d views played in sync,
// the cross-attention heat map linked to the playhead, a user's BVH as a source, long
// motions from a timeline, downloads and share links.
// The page's own module: the renderer and the exports; the model's runs in the workers only.
import init, { Renderer, toBvh, toGlb, toJson } from "./pkg/salad_view.js";
import { WorkerGenerator } from "./pkg/worker-client.js";
import { LIVE, liveSource, liveJoin, noAttention } from "./live.js";

const $ = (id) => document.getElementById(id);
const params = new URLSearchParams(location.search);
const state = { source: null, edited: null, shown: null, abort: null, playing: true, t: 0, speed: 1, last: performance.now(), dirty: true, busy: false, ready: false, live: null };

// ---- settings <-> URL (the share link): the shown motion's request, and its edit if any
const fields = { prompt: "prompt", seconds: "seconds", steps: "steps", guidance: "guidance", seed: "seed" };
const editFields = { word_swap: { target: "swapTarget", tau: "swapTau" }, refine: { target: "refineTarget" }, reweight: { word: "reweightWord", scale: "reweightScale" }, mirror: { mode: "mirrorMode" } };
for (const [k, id] of Object.entries(fields)) if (params.has(k)) $(id).value = params.get(k);
if (params.get("seed") === "random") { $("randomSeed").checked = true; }
if (params.get("footLock") === "0") { $("footLock").checked = false; }
if (editFields[params.get("edit")]) {
  $("editKind").value = params.get("edit");
  for (const [k, id] of Object.entries(editFields[params.get("edit")])) {
    if (!params.has(k)) continue;
    // The word list is filled once the model can split the prompt (updateWords).
    if (id === "reweightWord") $(id).add(new Option(params.get(k), params.get(k)));
    $(id).value = params.get(k);
  }
}
function settingsToUrl(req, edit) {
  const p = new URLSearchParams();
  p.set("prompt", req.prompt);
  p.set("seconds", String(req.frames / 20));
  for (const k of ["steps", "guidance", "seed"]) p.set(k, String(req[k]));
  if (!req.foot_lock) p.set("footLock", "0");
  if (edit) {
    p.set("edit", edit.kind);
    const named = { word_swap: { target: edit.target, tau: edit.source_fraction }, refine: { target: edit.target }, reweight: { word: edit.word, scale: edit.scale }, mirror: { mode: edit.mode } }[edit.kind];
    for (const [k, v] of Object.entries(named)) p.set(k, String(v));
  }
  for (const k of ["backend", "cpu", "sw", "workers"]) if (params.has(k)) p.set(k, params.get(k));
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
  // A message that begins with a file's name keeps its case.
  if (/[./\\]/.test(m.split(/[\s:]/)[0])) return m + ".";
  return m.charAt(0).toUpperCase() + m.slice(1) + ".";
}

// ---- the model, in a Web Worker (salad-web/worker's WorkerGenerator), so the page never freezes
let generator = null;
async function load() {
  const onProgress = (m) => {
    if (m.phase === "download") {
      $("progress").value = m.total ? m.loaded / m.total : 0;
      const mb = `${(m.loaded / 1e6).toFixed(1)} of ${(m.total / 1e6).toFixed(1)} MB`;
      status(m.cached ? `Reading the model from this browser's cache: ${mb}` : `Downloading the model: ${mb}`);
    } else if (m.phase === "build") {
      status("Preparing the model…");
    }
  };
  try {
    // ?workers=1 keeps generation on one worker (two on the CPU backend by default).
    const workers = params.has("workers") ? { workers: Number(params.get("workers")) } : {};
    generator = await WorkerGenerator.fromUrl("model/", { backend: params.get("backend") || "auto", cpu: params.get("cpu") || "ndarray", onProgress, ...workers });
  } catch (e) {
    status(explain(e), true);
    $("backend").textContent = "the model did not load";
    return;
  }
  state.ready = true;
  $("backend").textContent = `backend: ${generator.backend} — ${generator.backendReason}`;
  $("backend").dataset.backend = generator.backend;
  status("Ready. Type a prompt and press Generate.");
  $("progress").value = 0;
  setBusy(false);
  if (params.has("prompt") && editFields[params.get("edit")]) edit();
  else if (params.has("prompt")) generate();
}

// Progress and cancelling of one run: the Cancel button aborts its signal.
function runOptions() {
  state.abort = new AbortController();
  return { signal: state.abort.signal, onProgress: (done, total) => { $("progress").value = done / total; status(`Denoising: step ${done} of ${total}`); } };
}

// ---- views
let views = [];
async function setupViews() {
  await init();
  views = ["A", "B"].map((k) => {
    const canvas = $("scene" + k);
    let r = null;
    try { r = new Renderer(canvas); } catch (e) { status(explain(e), true); }
    // One pointer (mouse, pen or finger) turns the view; two fingers pinch to zoom.
    let drag = null, pinch = null, travel = 0;
    const down = new Map();
    const spread = () => { const [a, b] = [...down.values()]; return Math.hypot(a[0] - b[0], a[1] - b[1]) || 1; };
    canvas.addEventListener("pointerdown", (e) => {
      down.set(e.pointerId, [e.clientX, e.clientY]);
      try { canvas.setPointerCapture(e.pointerId); } catch { /* a pointer the browser no longer tracks */ }
      if (down.size === 2) { pinch = spread(); drag = null; } else if (down.size === 1) { drag = [e.clientX, e.clientY]; travel = 0; }
    });
    const up = (e) => {
      // A tap on the source's figure, with "keep and regenerate" chosen, picks a body part.
      if (e.type === "pointerup" && down.size === 1 && travel < 5 && k === "A" && r && $("editKind").value === "inpaint") {
        const box = canvas.getBoundingClientRect(), dpr = canvas.width / Math.max(1, box.width);
        const j = r.pick((e.clientX - box.left) * dpr, (e.clientY - box.top) * dpr, 30 * dpr);
        if (j !== undefined) togglePart(j);
      }
      down.delete(e.pointerId);
      if (down.size < 2) pinch = null;
      drag = down.size === 1 ? [...down.values()][0] : null;
    };
    canvas.addEventListener("pointerup", up);
    canvas.addEventListener("pointercancel", up);
    canvas.addEventListener("pointermove", (e) => {
      if (!down.has(e.pointerId) || !r) return;
      down.set(e.pointerId, [e.clientX, e.clientY]);
      if (pinch !== null && down.size === 2) {
        // A zoom step for every 15 % the fingers spread (in) or close (out).
        const steps = Math.trunc(Math.log(spread() / pinch) / Math.log(1.15));
        if (steps) { zoomBy(-steps); pinch *= 1.15 ** steps; }
        return;
      }
      if (!drag) return;
      const dx = e.clientX - drag[0], dy = e.clientY - drag[1];
      travel += Math.hypot(dx, dy);
      drag = [e.clientX, e.clientY];
      for (const v of views) v.r && v.r.orbit(-dx * 0.01, dy * 0.01);
      state.dirty = true;
    });
    // Arrow keys turn the camera, + and − zoom: the view works without a pointer.
    canvas.addEventListener("keydown", (e) => {
      const turn = { ArrowLeft: [0.1, 0], ArrowRight: [-0.1, 0], ArrowUp: [0, -0.1], ArrowDown: [0, 0.1] }[e.key];
      const zoom = { "+": -1, "=": -1, "-": 1, "_": 1 }[e.key];
      if (!turn && !zoom) return;
      e.preventDefault();
      if (turn) for (const v of views) v.r && v.r.orbit(turn[0], turn[1]);
      else zoomBy(zoom);
      state.dirty = true;
    });
    canvas.addEventListener("wheel", (e) => { e.preventDefault(); zoomBy(Math.sign(e.deltaY)); }, { passive: false });
    return { canvas, r, heat: $("heat" + k), word: $("heatWord" + k), motion: null };
  });
  for (const v of views) v.word.addEventListener("change", () => drawHeat(v));
  requestAnimationFrame(frame);
}

// The body parts of the latent (pipeline::inpaint::PART_NAMES) and their joints.
const PART_JOINTS = { root: [0], left_leg: [1, 4, 7, 10], right_leg: [2, 5, 8, 11], spine: [3, 6, 9], left_arm: [13, 16, 18, 20], right_arm: [14, 17, 19, 21], head: [12, 15] };

// Keep or regenerate the body part of joint `j` (a tap on the figure).
function togglePart(j) {
  const part = Object.keys(PART_JOINTS).find((p) => PART_JOINTS[p].includes(j));
  const box = part && document.querySelector(`#keepParts input[value="${part}"]`);
  if (!box) return;
  box.checked = !box.checked;
  status(`${part.replace("_", " ")}: ${box.checked ? "kept" : "regenerated"} (tap the figure to choose the parts to keep).`);
}

// Zoom both views by `steps` (positive: out); the net zoom is kept on #views for tests.
function zoomBy(steps) {
  for (let i = 0; i < Math.abs(steps); i++) for (const v of views) v.r && v.r.zoom(Math.sign(steps));
  const box = $("views");
  box.dataset.zoom = String(Number(box.dataset.zoom || 0) + steps);
  state.dirty = true;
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
  // While the model runs on the CPU, the view holds still: software WebGL would
  // take a core from the model's two workers.
  // Live playback goes on while the next window is made, and waits at the end for it.
  const held = state.busy && !state.live && $("backend").dataset.backend === "cpu";
  if (n && state.playing && !held) {
    const t = state.t + dt * 20 * state.speed;
    state.t = state.live ? Math.min(t, n - 1) : t % n;
    $("scrub").value = state.t;
    state.dirty = true;
  }
  const shown = views.filter((v) => v.r && v.canvas.offsetParent !== null);
  for (const v of shown) if (resize(v.canvas)) state.dirty = true;
  // Live on the CPU: draw at the motion's 20 fps, leaving the cores to the model's workers.
  const thin = state.live && state.busy && $("backend").dataset.backend === "cpu" && now - (state.drawn || 0) < 50;
  if (state.dirty && !thin) {
    state.drawn = now;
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

// The heat map of Figure 3: rows are body parts, columns latent frames (4 motion
// frames each), for one word; the time axis in seconds underneath, the colour
// scale in the legend beside it (0 to this word's largest weight).
function drawHeat(v) {
  const m = v.motion, c = v.heat;
  if (!m) return;
  const a = m.attention, w = a.words.length, P = a.parts.length, T = a.frames;
  if (!w || !P || !T) {
    // A user's capture, a long motion or a mirror: no words attended to.
    c.getContext("2d").clearRect(0, 0, c.width, c.height);
    c.setAttribute("aria-label", "No cross-attention map: this motion was not generated from one prompt");
    return;
  }
  const wi = Math.max(0, Math.min(w - 1, Number(v.word.value) || 0));
  const dpr = Math.min(window.devicePixelRatio || 1, 2);
  const W = Math.round(c.clientWidth * dpr), H = Math.round(c.clientHeight * dpr);
  if (c.width !== W || c.height !== H) { c.width = W; c.height = H; }
  const g = c.getContext("2d");
  const labelW = 70 * dpr, axisH = 14 * dpr, rowsH = H - axisH;
  g.clearRect(0, 0, W, H);
  let max = 1e-12;
  for (let p = 0; p < P; p++) for (let t = 0; t < T; t++) max = Math.max(max, a.data[(p * T + t) * w + wi]);
  const cw = (W - labelW) / T, ch = rowsH / P;
  g.font = `${10 * dpr}px system-ui`;
  for (let p = 0; p < P; p++) {
    for (let t = 0; t < T; t++) {
      const x = a.data[(p * T + t) * w + wi] / max;
      g.fillStyle = `rgb(${Math.round(255 * Math.min(1, x * 1.5))},${Math.round(255 * Math.max(0, x * 1.5 - 0.5))},${Math.round(80 + 120 * (1 - x))})`;
      g.fillRect(labelW + t * cw, p * ch, Math.ceil(cw), Math.ceil(ch));
    }
    g.fillStyle = "#333";
    g.fillText(a.parts[p], 2, p * ch + ch * 0.7);
  }
  // Seconds: a latent frame is 4 motion frames at 20 fps.
  const seconds = (T * 4) / 20, every = seconds > 6 ? 2 : 1;
  g.fillStyle = "#555";
  g.fillText("time (s)", 2, H - 3 * dpr);
  for (let s = 0; s <= seconds; s += every) {
    const x = labelW + (s * 5) * cw;
    g.fillRect(x, rowsH, dpr, 3 * dpr);
    g.fillText(String(s), Math.min(x + 2 * dpr, W - 12 * dpr), H - 2 * dpr);
  }
  const x = labelW + (state.t / 4) * cw;
  g.fillStyle = "#fff";
  g.fillRect(x - dpr, 0, 2 * dpr, rowsH);
  c.setAttribute("aria-label", `Cross-attention of “${a.words[wi]}” for each body part over ${seconds.toFixed(1)} s; strongest at ${strongest(a, wi)}`);
}

// Where a word's attention peaks, in words (for screen readers).
function strongest(a, wi) {
  const w = a.words.length, T = a.frames;
  let best = 0, at = 0;
  for (let i = 0; i < a.parts.length * T; i++) if (a.data[i * w + wi] > best) { best = a.data[i * w + wi]; at = i; }
  return `${a.parts[Math.floor(at / T)]}, ${((at % T) * 0.2).toFixed(1)} s`;
}

function show(source, edited, keepTime = false) {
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
  if (!keepTime) state.t = 0;
  keepBand();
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
  $("generate").disabled = $("variations").disabled = $("timelineBtn").disabled = b || !state.ready;
  $("editBtn").disabled = b || !state.ready || !state.source;
  $("liveBtn").disabled = !state.ready || (b && !state.live);
  $("cancel").disabled = !b;
}

// One run of the model: busy while it lasts, then its error or cancellation in words.
async function task(start, work) {
  setBusy(true);
  status(start);
  try {
    await work();
  } catch (e) {
    status(explain(e), e.name !== "AbortError");
  } finally {
    setBusy(false);
    $("progress").value = 0;
  }
}
const needPrompt = () => status("Type a prompt first, e.g. “a person walks forward”.", true);

async function generate() {
  if (state.busy) return;
  const r = request();
  if (!r.prompt) return needPrompt();
  const t0 = performance.now();
  await task("Starting…", async () => {
    const motion = await generator.generate(r, runOptions());
    showPicks(null);
    state.shown = r;
    settingsToUrl(r, null);
    show(motion, null);
    $("sourceTitle").textContent = r.prompt;
    const took = (performance.now() - t0) / 1000;
    const workers = await generator.workers();
    status(`Generated ${(motion.frames / 20).toFixed(1)} s of motion in ${took.toFixed(1)} s${workers > 1 ? " (two workers)" : ""}.`);
    updateWords();
  });
}

function editSpec() {
  const kind = $("editKind").value;
  if (kind === "word_swap") return { kind, target: $("swapTarget").value.trim(), source_fraction: Number($("swapTau").value) };
  if (kind === "refine") return { kind, target: $("refineTarget").value.trim() };
  if (kind === "reweight") return { kind, word: $("reweightWord").selectedOptions[0]?.textContent || "", scale: Number($("reweightScale").value) };
  return { kind, mode: $("mirrorMode").value };
}

// Four seeds of one prompt in one batch (seed, seed + 1, …): the first is shown,
// the buttons above the view switch between them; the one shown is the one an
// edit, a download or the share link takes.
async function variations() {
  if (state.busy) return;
  const r = request();
  if (!r.prompt) return needPrompt();
  const t0 = performance.now();
  await task("Starting…", async () => {
    const rs = [0, 1, 2, 3].map((i) => ({ ...r, seed: r.seed + i }));
    const motions = await generator.generateBatch(rs, runOptions());
    showPicks(rs.map((req, i) => ({ req, motion: motions[i] })));
    pick(0);
    status(`Generated 4 variations in ${((performance.now() - t0) / 1000).toFixed(1)} s; pick one above the view.`);
    updateWords();
  });
}

function showPicks(picks) {
  state.picks = picks;
  const box = $("picks");
  box.innerHTML = "";
  box.hidden = !picks;
  (picks || []).forEach(({ req }, i) => {
    const b = document.createElement("button");
    b.textContent = `${i + 1}`;
    b.setAttribute("aria-label", `Variation ${i + 1} (seed ${req.seed})`);
    b.onclick = () => pick(i);
    box.appendChild(b);
  });
}

function pick(i) {
  const { req, motion } = state.picks[i];
  state.shown = req;
  $("seed").value = req.seed;
  settingsToUrl(req, null);
  show(motion, null);
  $("sourceTitle").textContent = `${req.prompt} (seed ${req.seed})`;
  [...$("picks").children].forEach((b, k) => b.setAttribute("aria-pressed", String(k === i)));
}

// The edit of the motion on screen: its own request (prompt, length, seed), so a
// random seed is not drawn again; from a share link, the link's settings.
async function edit() {
  if (state.busy) return;
  const kind = $("editKind").value;
  if (kind === "inpaint") return inpaint();
  if (kind === "reflect") return reflect();
  if (state.source && !state.shown) return editCapture();
  const r = { ...(state.shown || request()), edit: editSpec() };
  await task("Editing…", async () => {
    const res = await generator.edit(r, runOptions());
    showPicks(null);
    const { edit: _, ...source } = r;
    state.shown = source;
    settingsToUrl(source, r.edit);
    show(res.source, res.edited);
    $("sourceTitle").textContent = "Source: " + r.prompt;
    $("editedTitle").textContent = editTitle(r.edit);
    status("Edited (left: source, right: edit; same seed).");
  });
}

// The edited view's title for an attention edit.
function editTitle(e) {
  return "Edited: " + ({ word_swap: "word swap → " + e.target, refine: "refined → " + e.target, reweight: `“${e.word}” × ${e.scale}`, mirror: "mirrored " + e.mode })[e.kind];
}

// An attention edit of a motion not generated here (a BVH of the user's, a long
// motion): the model finds its noise by DDIM inversion under the prompt box's text,
// which should describe it, then edits from that noise.
async function editCapture() {
  const prompt = $("prompt").value.trim();
  if (!prompt) return status("Describe the motion in the prompt box first (e.g. “a person walks forward”): the edit finds its noise under that description.", true);
  const { m, cropped } = sourceUpTo(generator.limits.max_frames);
  const r = { prompt, source: m, steps: Number($("steps").value), guidance: Number($("guidance").value), seed: Number($("seed").value), foot_lock: $("footLock").checked, edit: editSpec() };
  await task("Inverting, then editing…", async () => {
    const res = await generator.edit(r, runOptions());
    showPicks(null);
    show(res.source, res.edited);
    $("sourceTitle").textContent = `Regenerated from its inverted noise: ${prompt}`;
    $("editedTitle").textContent = editTitle(r.edit);
    status(`Edited the motion by DDIM inversion under “${prompt}” (left: the motion regenerated from its inverted noise, closer at lower guidance; right: the edit)${cropped ? "; its first 9.8 s" : ""}.`);
  });
}

// The source of an edit: the motion on screen, its first `max` frames when it is longer
// (the attention edits take one window, 9.8 s; inpainting runs windows up to 120 s).
function sourceUpTo(max) {
  const m = state.source;
  if (m.frames <= max) return { m, cropped: false };
  const crop = { fps: m.fps, frames: max, joints: m.joints.slice(0, max * 66), features: m.features.slice(0, max * 263), attention: noAttention() };
  return { m: crop, cropped: true };
}

// The kept frames (seconds → frames at 20 fps) and parts of the form; an empty
// range keeps no frames.
function keepSpec(frames) {
  const parts = [...document.querySelectorAll("#keepParts input:checked")].map((c) => c.value);
  const [from, to] = [$("keepFrom").value, $("keepTo").value];
  const keep = { parts, frames: [] };
  if (from !== "" || to !== "") {
    const a = Math.round(Number(from || 0) * 20), b = Math.round(Number(to === "" ? frames / 20 : to) * 20);
    keep.frames.push([a, b]);
  }
  return keep;
}

// The kept span on the playback bar while inpainting is chosen; the two buttons set
// its ends from the playhead, on the latent's 0.2 s steps.
function keepBand() {
  const n = frames(), bar = $("scrub"), [from, to] = [$("keepFrom").value, $("keepTo").value];
  if (!n || $("editKind").value !== "inpaint" || (from === "" && to === "")) {
    bar.style.background = "";
    bar.removeAttribute("aria-valuetext");
    return;
  }
  const pct = (f) => Math.max(0, Math.min(100, (100 * f) / Math.max(1, n - 1)));
  const a = pct(Number(from || 0) * 20), b = pct(to === "" ? n : Number(to) * 20);
  bar.style.background = `linear-gradient(to right, transparent ${a}%, #8ab4f8 ${a}%, #8ab4f8 ${b}%, transparent ${b}%)`;
  bar.setAttribute("aria-valuetext", `frame ${Math.round(state.t)}; kept ${from || 0} to ${to === "" ? (n / 20).toFixed(1) : to} s`);
}
const playheadSeconds = () => ((Math.round(state.t / 4) * 4) / 20).toFixed(1);

// Keep parts and frames of the motion on screen and regenerate the rest under a prompt.
async function inpaint() {
  if (!state.source) return status("Generate a motion or open a BVH file first: inpainting keeps parts of it.", true);
  const prompt = $("inpaintPrompt").value.trim();
  if (!prompt) return status("Type a prompt for the parts to regenerate, e.g. “a person waves with both hands”.", true);
  const longest = generator.limits.max_long_frames;
  const { m, cropped } = sourceUpTo(longest);
  const keep = keepSpec(Math.floor(m.frames / 4) * 4); // the model takes whole 4-frame tokens
  const r = { prompt, source: m, keep, steps: Number($("steps").value), guidance: Number($("guidance").value), seed: Number($("seed").value), foot_lock: $("footLock").checked };
  await task("Inpainting…", async () => {
    const edited = await generator.inpaint(r, runOptions());
    showPicks(null);
    show(m, edited);
    const what = [keep.parts.length ? keep.parts.join(", ") : "", keep.frames.length ? `${keep.frames[0][0] / 20}-${keep.frames[0][1] / 20} s` : ""].filter(Boolean).join(" and ");
    $("editedTitle").textContent = `Kept ${what}; the rest: ${prompt}`;
    status(`Inpainted (left: source, right: the kept ${what} with the rest regenerated)${cropped ? `; the source's first ${longest / 20} s, the longest inpainting` : ""}.`);
  });
}

async function reflect() {
  if (!state.source) return status("Generate a motion or open a BVH file first.", true);
  await task("Mirroring…", async () => {
    const mirrored = await generator.reflect(state.source);
    show(state.source, mirrored);
    $("editedTitle").textContent = "Exact mirror (left and right swapped)";
    status("Mirrored exactly (left: source, right: mirror).");
  });
}

// The share link holds generations and their edits; other motions clear it.
function clearUrl() {
  const p = new URLSearchParams();
  for (const k of ["backend", "cpu", "sw", "workers"]) if (params.has(k)) p.set(k, params.get(k));
  history.replaceState(null, "", "?" + p.toString());
}

// A BVH file of the user's (picked or dropped) as the source: retargeted to the
// 22 joints in the worker; an unreadable file is told and changes nothing.
async function openBvh(file) {
  if (state.busy || !state.ready) return status("Wait until the model has loaded (and any run has finished), then open the file again.", true);
  await task(`Reading ${file.name}…`, async () => {
    const motion = await generator.motionFromBvh(await file.arrayBuffer(), file.name);
    showPicks(null);
    state.shown = null;
    clearUrl();
    show(motion, null);
    $("sourceTitle").textContent = `Your motion: ${file.name}`;
    const { max_frames, max_long_frames } = generator.limits;
    const long = motion.frames > max_long_frames ? `; inpainting uses its first ${max_long_frames / 20} s, the other edits its first ${max_frames / 20} s` : motion.frames > max_frames ? `; the attention edits use its first ${max_frames / 20} s` : "";
    status(`Opened ${file.name}: ${(motion.frames / 20).toFixed(1)} s at 20 fps${long}. Keep and regenerate parts of it, mirror it, or describe it in the prompt box for the other edits.`);
    $("editKind").value = "inpaint";
    $("editKind").onchange();
  });
}

// "prompt | seconds" a line → back-to-back segments.
function timelineSegments() {
  const segments = [];
  let t = 0;
  for (const [i, line] of $("timeline").value.split("\n").entries()) {
    if (!line.trim()) continue;
    const [prompt, secs] = line.split("|").map((s) => s.trim());
    const d = Number(secs);
    if (!prompt || !(d > 0)) throw new Error(`line ${i + 1} of the timeline is not “prompt | seconds”: “${line.trim()}”`);
    segments.push({ prompt, start: t, end: t + d });
    t += d;
  }
  if (!segments.length) throw new Error("the timeline is empty: write “a person walks | 6”, one prompt a line");
  return segments;
}

async function longMotion() {
  if (state.busy) return;
  let segments;
  try { segments = timelineSegments(); } catch (e) { return status(explain(e), true); }
  const t0 = performance.now();
  const r = { segments, steps: Number($("steps").value), guidance: Number($("guidance").value), seed: Number($("seed").value), foot_lock: $("footLock").checked };
  await task("Starting…", async () => {
    const motion = await generator.timeline(r, runOptions());
    showPicks(null);
    state.shown = null;
    clearUrl();
    show(motion, null);
    $("sourceTitle").textContent = segments.map((s) => s.prompt).join(" → ");
    status(`Generated a ${(motion.frames / 20).toFixed(1)} s long motion of ${segments.length} prompts in ${((performance.now() - t0) / 1000).toFixed(1)} s.`);
  });
}

// ---- live: the motion keeps playing; while the playhead is in the last window,
// the next is inpainted from that window's last 2 s under the prompt box's text
// and joined on (web/live.js). The buffer keeps its last 60 s.
const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

async function live() {
  if (state.live) {
    state.live.stop = true;
    if (state.abort) state.abort.abort();
    return;
  }
  if (state.busy) return;
  const first = request();
  if (!first.prompt) return needPrompt();
  state.live = { stop: false };
  $("liveBtn").textContent = "Stop live";
  $("liveBtn").setAttribute("aria-pressed", "true");
  let made = 0;
  await task("Starting live…", async () => {
    let buf = await generator.generate({ ...first, frames: LIVE.window }, runOptions());
    showPicks(null);
    state.shown = null;
    clearUrl();
    show(buf, null);
    state.playing = true;
    $("sourceTitle").textContent = "Live: " + first.prompt;
    let total = buf.frames;
    for (made = 1; !state.live.stop; made++) {
      // One window ahead: wait until the playhead is in the buffer's last window.
      while (!state.live.stop && buf.frames - state.t > LIVE.window - LIVE.overlap) await sleep(100);
      if (state.live.stop) break;
      const prompt = $("prompt").value.trim() || first.prompt;
      const t0 = performance.now();
      const r = { prompt, source: liveSource(buf), keep: { frames: [[0, LIVE.overlap]], parts: [] }, steps: first.steps, guidance: first.guidance, seed: first.seed + made, foot_lock: first.foot_lock };
      const next = await generator.inpaint(r, { signal: runOptions().signal });
      const took = (performance.now() - t0) / 1000;
      const joined = liveJoin(buf, next);
      buf = joined.motion;
      total += next.frames - LIVE.overlap;
      const t = Math.max(0, state.t - joined.dropped);
      show(buf, null, true);
      state.t = t;
      $("sourceTitle").textContent = "Live: " + prompt;
      status(`Live: window ${made + 1} (“${prompt}”), ${(total / 20).toFixed(1)} s so far; the last 7.8 s took ${took.toFixed(1)} s to make.`);
    }
  });
  const stopped = state.live.stop;
  state.live = null;
  $("liveBtn").textContent = "Play live";
  $("liveBtn").setAttribute("aria-pressed", "false");
  setBusy(false);
  if (stopped && $("status").className !== "error") status(`Live stopped after ${made} windows; the motion on screen can be downloaded or edited.`);
}

// The words of the prompt for re-weighting; an error (the worker's or the
// tokenizer's) empties the list and says why beside it.
async function updateWords() {
  const sel = $("reweightWord");
  const keep = sel.value;
  try {
    const words = await generator.words($("prompt").value);
    sel.innerHTML = "";
    words.forEach((w) => sel.add(new Option(w, w)));
    if (words.includes(keep)) sel.value = keep;
    $("reweightHint").textContent = "";
  } catch (e) {
    sel.innerHTML = "";
    $("reweightHint").textContent = "No words to re-weight: " + explain(e);
  }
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
$("variations").onclick = variations;
$("editBtn").onclick = edit;
$("timelineBtn").onclick = longMotion;
$("liveBtn").onclick = live;
$("bvhFile").onchange = () => { const f = $("bvhFile").files[0]; if (f) openBvh(f); $("bvhFile").value = ""; };
// A BVH dropped on the views opens as the source.
$("views").addEventListener("dragover", (e) => { e.preventDefault(); $("views").classList.add("dragover"); });
$("views").addEventListener("dragleave", () => $("views").classList.remove("dragover"));
$("views").addEventListener("drop", (e) => {
  e.preventDefault();
  $("views").classList.remove("dragover");
  const f = e.dataTransfer && e.dataTransfer.files[0];
  if (f) openBvh(f);
});
$("cancel").onclick = () => state.abort && state.abort.abort();
$("play").onclick = () => {
  state.playing = !state.playing;
  $("play").textContent = state.playing ? "Pause" : "Play";
  $("play").setAttribute("aria-label", $("play").textContent);
};
$("scrub").oninput = () => { state.t = Number($("scrub").value); state.dirty = true; };
$("speed").onchange = () => { state.speed = Number($("speed").value); };
$("editKind").onchange = () => { for (const d of document.querySelectorAll(".edit-kind")) d.hidden = d.dataset.kind !== $("editKind").value; keepBand(); };
$("keepFromHere").onclick = () => { $("keepFrom").value = playheadSeconds(); keepBand(); };
$("keepToHere").onclick = () => { $("keepTo").value = playheadSeconds(); keepBand(); };
$("keepClear").onclick = () => { $("keepFrom").value = $("keepTo").value = ""; keepBand(); };
$("keepFrom").oninput = $("keepTo").oninput = keepBand;
$("reweightScale").oninput = () => { $("reweightScaleOut").textContent = $("reweightScale").value; };
$("prompt").addEventListener("change", () => state.ready && updateWords());
$("dlBvh").onclick = () => guard(() => download(slug() + ".bvh", toBvh(state.source), "text/plain"));
$("dlGlb").onclick = () => guard(() => download(slug() + ".glb", toGlb(state.source), "model/gltf-binary"));
$("dlJson").onclick = () => guard(() => download(slug() + ".json", toJson(state.source), "application/json"));
$("dlEditBvh").onclick = () => guard(() => download(slug() + "-edited.bvh", toBvh(state.edited), "text/plain"));
$("dlEditGlb").onclick = () => guard(() => download(slug() + "-edited.glb", toGlb(state.edited), "model/gltf-binary"));
$("dlEditJson").onclick = () => guard(() => download(slug() + "-edited.json", toJson(state.edited), "application/json"));
$("share").onclick = async () => { try { await navigator.clipboard.writeText(location.href); status("Link copied."); } catch { status("Copy this page's address to share: " + location.href); } };
document.addEventListener("keydown", (e) => { if (e.key === "Enter" && (e.ctrlKey || e.metaKey)) generate(); });

setupViews().catch((e) => status(explain(e), true));
load();
// The service worker keeps the page and the wasm module for the next visit, offline
// too (?sw=0 goes without); the model's files are cached by the loader itself.
if ("serviceWorker" in navigator && params.get("sw") !== "0") {
  navigator.serviceWorker.register("sw.js").catch((e) => console.warn("the page will not work offline:", e.message));
}
