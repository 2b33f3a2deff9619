// End-to-end test of the page (web/, built by scripts/build-web.sh) in headless Chromium:
//   npm i --prefix tests/browser && node --test tests/browser/e2e.test.mjs
// Loads the page, types a prompt, generates, checks the 3-D view is not blank, runs one
// edit (the shown source kept, the edit in the share link, which reopens it), downloads
// BVH and glTF, runs axe-core at desktop and phone widths and saves screenshots to
// target/e2e/. A second test stops the server and generates again from the caches,
// then serves a new bundle and checks it replaces the cached one.
import { test } from "node:test";
import assert from "node:assert/strict";
import { copyFileSync, existsSync, mkdirSync, mkdtempSync, readFileSync, readdirSync, rmSync, symlinkSync, writeFileSync } from "node:fs";
import { createHash } from "node:crypto";
import { tmpdir } from "node:os";
import { join } from "node:path";
import { root, serveWeb, launch } from "./page.mjs";

const out = join(root, "target", "e2e");
mkdirSync(out, { recursive: true });
const statusIs = (page, re, timeout = 300_000) =>
  page.waitForFunction((src) => new RegExp(src).test(document.getElementById("status").textContent) || document.getElementById("status").className === "error", re.source, { timeout });
const ready = (page) => page.waitForFunction(() => /^backend:|did not load/.test(document.getElementById("backend").textContent), null, { timeout: 300_000 });
async function downloadText(page, button) {
  const [dl] = await Promise.all([page.waitForEvent("download"), page.click(button)]);
  const p = join(out, "dl-" + Date.now() + "-" + dl.suggestedFilename());
  await dl.saveAs(p);
  return readFileSync(p, "utf8");
}
// axe-core's serious and critical findings, as lines a reader can act on.
async function axe(page) {
  await page.addScriptTag({ path: join(root, "tests/browser/node_modules/axe-core/axe.min.js") });
  const r = await page.evaluate(() => window.axe.run(document, { resultTypes: ["violations"] }));
  return r.violations.filter((v) => v.impact === "serious" || v.impact === "critical")
    .map((v) => `${v.impact} ${v.id}: ${v.help} (${v.nodes.map((n) => n.target.join(" ")).join(", ")})`);
}

function parseBvh(text) {
  const [head, motion] = text.split(/\nMOTION\s*\n/);
  assert.ok(head.startsWith("HIERARCHY"), "BVH starts with HIERARCHY");
  assert.ok(motion, "BVH has a MOTION section");
  const channels = [...head.matchAll(/CHANNELS\s+(\d+)/g)].reduce((s, m) => s + Number(m[1]), 0);
  const joints = (head.match(/\b(ROOT|JOINT)\b/g) || []).length;
  const lines = motion.trim().split("\n");
  const frames = Number(/Frames:\s*(\d+)/.exec(lines[0])[1]);
  const ft = Number(/Frame Time:\s*([\d.]+)/.exec(lines[1])[1]);
  const rows = lines.slice(2).map((l) => l.trim().split(/\s+/).map(Number));
  assert.equal(rows.length, frames, "one line per frame");
  for (const r of rows) { assert.equal(r.length, channels); assert.ok(r.every(Number.isFinite)); }
  return { joints, channels, frames, ft };
}

test("the page generates, edits, draws and downloads", { timeout: 600_000 }, async () => {
  const server = await serveWeb();
  const browser = await launch(["--disable-gpu"]);
  const errors = [];
  try {
    const page = await browser.newPage({ viewport: { width: 1280, height: 900 }, acceptDownloads: true });
    page.on("pageerror", (e) => errors.push(e.message));
    page.on("console", (m) => { if (m.type() === "error") errors.push(m.text()); });
    // The console's 404 line names no file: say which.
    page.on("response", (r) => { if (r.status() >= 400) errors.push(`${r.status()} ${r.url()}`); });
    await page.goto(server.url + "?steps=4&seconds=2&seed=5");
    await page.waitForFunction(() => document.getElementById("backend").textContent.startsWith("backend:"), null, { timeout: 300_000 });
    const backend = await page.textContent("#backend");
    assert.match(backend, /backend: (cpu|webgpu) — \S/);
    const blank = await page.locator("#sceneA").screenshot();
    await page.fill("#prompt", "a person jumps up and down");
    await page.click("#generate");
    await page.waitForFunction(() => /^Generated/.test(document.getElementById("status").textContent) || document.getElementById("status").className === "error", null, { timeout: 300_000 });
    assert.match(await page.textContent("#status"), /^Generated/);
    assert.match(page.url(), /prompt=a\+person\+jumps/, "settings are in the URL");
    await page.waitForTimeout(500);
    const drawn = await page.locator("#sceneA").screenshot();
    assert.ok(drawn.length > 5000, `the 3-D view is not blank (${drawn.length} bytes of PNG)`);
    assert.notDeepEqual(drawn, blank, "the figure appears");
    // One edit: mirror the upper body.
    await page.selectOption("#editKind", "mirror");
    await page.selectOption("#mirrorMode", "upper");
    await page.click("#editBtn");
    await page.waitForFunction(() => /^Edited/.test(document.getElementById("status").textContent) || document.getElementById("status").className === "error", null, { timeout: 300_000 });
    assert.match(await page.textContent("#status"), /^Edited/);
    assert.ok(await page.locator("#sceneB").isVisible(), "source and edit side by side");
    // A bad setting is explained in words.
    await page.fill("#steps", "0");
    await page.click("#generate");
    await page.waitForFunction(() => document.getElementById("status").className === "error", null, { timeout: 60_000 });
    assert.match(await page.textContent("#status"), /steps must be between/i);
    await page.fill("#steps", "4");
    // Download the BVH and parse it.
    const [dl] = await Promise.all([page.waitForEvent("download"), page.click("#dlBvh")]);
    await dl.saveAs(join(out, "motion.bvh"));
    const bvh = parseBvh(readFileSync(join(out, "motion.bvh"), "utf8"));
    assert.equal(bvh.joints, 22);
    assert.equal(bvh.frames, 40);
    assert.ok(Math.abs(bvh.ft - 0.05) < 1e-6);
    // And the glTF binary (its contents are checked by tests/npm/glb.test.mjs).
    const [glb] = await Promise.all([page.waitForEvent("download"), page.click("#dlGlb")]);
    assert.match(glb.suggestedFilename(), /\.glb$/);
    await glb.saveAs(join(out, "motion.glb"));
    const bytes = readFileSync(join(out, "motion.glb"));
    assert.equal(bytes.subarray(0, 4).toString("latin1"), "glTF");
    assert.equal(bytes.readUInt32LE(8), bytes.length, "the GLB header's length is the file's");
    // The heat map says what its axes and colours are.
    assert.match(await page.textContent("#heatLegendA"), /low.*high.*body parts.*time \(s\)/s);
    assert.ok(await page.locator("#heatLegendA").isVisible());
    await page.screenshot({ path: join(out, "page.png") });
    assert.deepEqual(await axe(page), [], "no serious or critical accessibility findings at 1280 px");

    // Keyboard: Tab from the prompt reaches Generate; Space on the play button pauses.
    await page.focus("#prompt");
    let reached = false;
    for (let i = 0; i < 12 && !reached; i++) {
      await page.keyboard.press("Tab");
      reached = await page.evaluate(() => document.activeElement.id === "generate");
    }
    assert.ok(reached, "Tab reaches the Generate button");
    await page.focus("#play");
    await page.keyboard.press("Space");
    assert.equal(await page.textContent("#play"), "Play", "Space on the play button pauses");
    await page.keyboard.press("Space");

    // Phone width: one column, nothing wider than the screen, still no serious findings.
    await page.setViewportSize({ width: 390, height: 844 });
    await page.waitForTimeout(300);
    const wide = await page.evaluate(() => document.documentElement.scrollWidth);
    assert.ok(wide <= 391, `the page fits 390 px (scrollWidth ${wide})`);
    await page.screenshot({ path: join(out, "page-390.png"), fullPage: true });
    assert.deepEqual(await axe(page), [], "no serious or critical accessibility findings at 390 px");
    await page.setViewportSize({ width: 1280, height: 900 });
    assert.deepEqual(errors, [], "no errors in the console");
  } finally {
    await browser.close();
    server.close();
  }
});

test("page fixes and variations: the edit keeps the shown source, the link carries the edit, four seeds, word errors are told", { timeout: 600_000 }, async (t) => {
  const server = await serveWeb();
  const browser = await launch(["--disable-gpu"]);
  try {
    const page = await browser.newPage({ viewport: { width: 1280, height: 900 }, acceptDownloads: true });
    await page.goto(server.url + "?steps=3&seconds=2&seed=5&sw=0");
    await ready(page);
    await page.fill("#prompt", "a person waves with the right hand");
    await page.check("#randomSeed");
    await page.click("#generate");
    await statusIs(page, /^Generated/);
    const shown = await downloadText(page, "#dlJson");
    const seed = await page.inputValue("#seed");

    await t.test("an edit with a random seed edits the motion on screen", async () => {
      await page.selectOption("#editKind", "mirror");
      await page.selectOption("#mirrorMode", "all");
      await page.click("#editBtn");
      await statusIs(page, /^Edited/);
      assert.match(await page.textContent("#status"), /^Edited/);
      assert.equal(await page.inputValue("#seed"), seed, "no new seed was drawn");
      assert.equal(await downloadText(page, "#dlJson"), shown, "the edit's source is the motion that was shown");
    });

    await t.test("the share link carries the edit and reopens it", async () => {
      const link = new URL(page.url());
      assert.equal(link.searchParams.get("edit"), "mirror");
      assert.equal(link.searchParams.get("mode"), "all");
      assert.equal(link.searchParams.get("seed"), seed);
      const other = await browser.newPage({ viewport: { width: 1280, height: 900 }, acceptDownloads: true });
      await other.goto(link.href);
      await ready(other);
      await statusIs(other, /^Edited/);
      assert.match(await other.textContent("#status"), /^Edited/);
      assert.match(await other.textContent("#editedTitle"), /mirrored all/);
      assert.equal(await downloadText(other, "#dlJson"), shown, "the link's source is the shared one");
      await other.close();
    });

    await t.test("four variations in one batch, each the motion of its seed", async () => {
      await page.fill("#prompt", "a person jumps");
      await page.uncheck("#randomSeed");
      await page.fill("#seed", "40");
      await page.click("#variations");
      await statusIs(page, /^Generated 4 variations/);
      assert.match(await page.textContent("#status"), /^Generated 4 variations/);
      assert.equal(await page.locator("#picks button").count(), 4);
      await page.click("#picks button:nth-child(3)");
      assert.equal(await page.inputValue("#seed"), "42");
      assert.equal(await page.getAttribute("#picks button:nth-child(3)", "aria-pressed"), "true");
      assert.match(page.url(), /seed=42/);
      const picked = JSON.parse(await downloadText(page, "#dlJson"));
      await page.click("#generate");
      await statusIs(page, /^Generated [\d.]+ s of motion/);
      const alone = JSON.parse(await downloadText(page, "#dlJson"));
      const a = picked.joints.flat(Infinity), b = alone.joints.flat(Infinity);
      assert.equal(a.length, b.length);
      const diff = a.reduce((m, v, i) => Math.max(m, Math.abs(v - b[i])), 0);
      assert.ok(diff < 1e-4, `the third variation is seed 42's motion (max difference ${diff} m)`);
      assert.ok(await page.locator("#picks").isHidden(), "a single generation hides the picks");
    });

    await t.test("a prompt the tokenizer refuses empties the word list and says why", async () => {
      await page.selectOption("#editKind", "reweight");
      assert.ok((await page.locator("#reweightWord option").count()) > 0, "the words of the prompt are listed");
      await page.fill("#prompt", "");
      await page.locator("#prompt").dispatchEvent("change");
      await page.waitForFunction(() => document.getElementById("reweightHint").textContent !== "", null, { timeout: 30_000 });
      assert.match(await page.textContent("#reweightHint"), /No words/);
      assert.equal(await page.locator("#reweightWord option").count(), 0);
      await page.fill("#prompt", "a person walks");
      await page.locator("#prompt").dispatchEvent("change");
      await page.waitForFunction(() => document.getElementById("reweightWord").options.length === 3, null, { timeout: 30_000 });
      assert.equal(await page.textContent("#reweightHint"), "");
    });
  } finally {
    await browser.close();
    await server.close();
  }
});

// A copy of web/ whose model files can be replaced: the page's files copied, pkg/ linked.
function webCopy() {
  const dir = mkdtempSync(join(tmpdir(), "salad-page-"));
  const web = join(root, "web");
  for (const f of ["index.html", "app.js", "live.js", "style.css", "sw.js", "shell.js"]) copyFileSync(join(web, f), join(dir, f));
  symlinkSync(join(web, "pkg"), join(dir, "pkg"));
  mkdirSync(join(dir, "model"));
  for (const f of readdirSync(join(web, "model"))) {
    if (f === "model.json" || f === "Std.npy") copyFileSync(join(web, "model", f), join(dir, "model", f));
    else symlinkSync(join(web, "model", f), join(dir, "model", f));
  }
  return dir;
}

// A new bundle in place: Std.npy with its last value changed a little, and a manifest that says so.
function replaceBundle(dir) {
  const std = readFileSync(join(dir, "model", "Std.npy"));
  std.writeFloatLE(std.readFloatLE(std.length - 4) * 1.01, std.length - 4);
  writeFileSync(join(dir, "model", "Std.npy"), std);
  const m = JSON.parse(readFileSync(join(dir, "model", "model.json"), "utf8"));
  m.files["Std.npy"] = { bytes: std.length, sha256: createHash("sha256").update(std).digest("hex") };
  m.description = "the same model with another Std.npy";
  writeFileSync(join(dir, "model", "model.json"), JSON.stringify(m, null, 2));
  return m.files["Std.npy"].sha256;
}

const modelKeys = (page) => page.evaluate(async () => (await (await caches.open("salad-model")).keys()).map((r) => r.url));

test("a second visit works with the server stopped, and a new bundle replaces the cached one", { timeout: 600_000 }, async () => {
  const dir = webCopy();
  let server = await serveWeb(dir);
  const browser = await launch(["--disable-gpu"]);
  const errors = [];
  try {
    const context = await browser.newContext({ viewport: { width: 1280, height: 900 } });
    const page = await context.newPage();
    page.on("pageerror", (e) => errors.push(e.message));
    const generate = async () => {
      await page.click("#generate");
      await statusIs(page, /^Generated/);
      assert.match(await page.textContent("#status"), /^Generated/);
    };
    await page.goto(server.url + "?steps=2&seconds=2&seed=1");
    await ready(page);
    await page.evaluate(() => navigator.serviceWorker.ready);
    await generate();
    const first = await modelKeys(page);
    assert.equal(first.length, 8, `the manifest and seven files are cached: ${first}`);

    await server.close();
    await page.reload();
    await ready(page);
    assert.match(await page.textContent("#backend"), /^backend:/, "the model loads with the server stopped");
    await generate();

    const oldStd = JSON.parse(readFileSync(join(dir, "model", "model.json"), "utf8")).files["Std.npy"].sha256;
    const newStd = replaceBundle(dir);
    server = await serveWeb(dir, server.port);
    await page.reload();
    await ready(page);
    await generate();
    const second = await modelKeys(page);
    assert.equal(second.length, 8, `still one bundle cached: ${second}`);
    assert.ok(second.some((u) => u.endsWith("Std.npy?sha256=" + newStd)), "the new Std.npy is cached");
    assert.ok(!second.some((u) => u.includes(oldStd)), "the old Std.npy is gone");

    await server.close();
    await page.reload();
    await ready(page);
    await generate();
    assert.deepEqual(errors, [], "no errors on the page");
  } finally {
    await browser.close();
    await server.close();
    rmSync(dir, { recursive: true, force: true });
  }
});

// Share links are outside input: random values for every parameter the page reads (a
// seeded draw, so a failure reproduces) must end in a motion or a message, never an
// uncaught error or a page stuck loading; where the model loaded, the page still
// generates after the bad link.
test("share links with bad parameters are explained, and the page stays usable", { timeout: 600_000 }, async () => {
  const values = {
    prompt: ["", "a person walks", "<img src=x onerror=alert(1)>", "é".repeat(400), "%", "a person\u0000jumps"],
    seconds: ["", "0", "-1", "abc", "1e309", "NaN", "2", "9.8", "9.81"],
    steps: ["", "0", "-3", "abc", "1e9", "2", "2.5"],
    guidance: ["", "-1", "abc", "1e309", "NaN", "5"],
    seed: ["", "-1", "abc", "1e30", "random", "7"],
    footLock: ["0", "1", "x"],
    edit: ["", "mirror", "word_swap", "reweight", "refine", "nonsense"],
    target: ["", "a person runs", "x".repeat(2000)],
    tau: ["", "-1", "2", "abc", "0.2"],
    word: ["", "walks", "zzz"],
    scale: ["", "abc", "-5", "1e309", "2"],
    mode: ["", "all", "upper", "sideways"],
    backend: ["", "auto", "cpu", "quantum"],
    cpu: ["", "ndarray", "abacus"],
    workers: ["", "1", "0", "-2", "abc"],
  };
  // mulberry32: a seeded draw whose low bits are as random as its high ones.
  let s = 12345;
  const rand = (n) => {
    s = (s + 0x6d2b79f5) | 0;
    let t = Math.imul(s ^ (s >>> 15), 1 | s);
    t = (t + Math.imul(t ^ (t >>> 7), 61 | t)) ^ t;
    return Math.floor((((t ^ (t >>> 14)) >>> 0) / 4294967296) * n);
  };
  const server = await serveWeb();
  const browser = await launch(["--disable-gpu"]);
  try {
    for (let i = 0; i < 10; i++) {
      const q = new URLSearchParams({ sw: "0" });
      for (const [k, pool] of Object.entries(values)) if (rand(3) > 0) q.set(k, pool[rand(pool.length)]);
      // Keep each case short: a valid small step count unless this case draws a bad one.
      if (!q.has("steps") || q.get("steps") === "1e9") q.set("steps", "2");
      console.log(`share link ${i}: ?${String(q).slice(0, 160)}`);
      const page = await browser.newPage({ viewport: { width: 1280, height: 900 } });
      const errors = [];
      page.on("pageerror", (e) => errors.push(e.message));
      await page.goto(server.url + "?" + q);
      const loaded = await page.waitForFunction(() => {
        const st = document.getElementById("status"), b = document.getElementById("backend").textContent;
        if (/did not load/.test(b)) return "failed";
        if (!/^backend:/.test(b) || /Denoising|Preparing|Reading|Downloading|Encoding|Editing/.test(st.textContent)) return false;
        return st.className === "error" || /^(Generated|Edited|Ready)/.test(st.textContent) ? "ready" : false;
      }, null, { timeout: 240_000 }).then((h) => h.jsonValue());
      const status = await page.textContent("#status");
      assert.deepEqual(errors, [], `no uncaught errors for ?${q}`);
      assert.ok(status.trim().length > 0, `the page says something for ?${q}`);
      if (loaded === "ready") {
        await page.fill("#prompt", "a person walks forward");
        await page.fill("#seconds", "2");
        await page.fill("#steps", "2");
        await page.fill("#guidance", "5");
        await page.uncheck("#randomSeed");
        await page.fill("#seed", "1");
        await page.click("#generate");
        await statusIs(page, /^Generated/, 120_000);
        assert.match(await page.textContent("#status"), /^Generated/, `the page generates after ?${q}`);
      } else {
        assert.match(status, /\S/, `a reason is given when the model does not load for ?${q}`);
      }
      await page.close();
    }
  } finally {
    await browser.close();
    await server.close();
  }
});

// Beyond the paper's edits, as a user does them: open a capture of their own (a BVH of the
// iClone rig from the repository's synthetic tree), keep its legs and regenerate the rest,
// mirror it exactly, and generate a long motion from a timeline; an unreadable file, an
// attention edit of a capture and a bad timeline line are told, and the page generates after.
test("a user's BVH, keep-and-regenerate, the exact mirror and a long motion", { timeout: 600_000 }, async (t) => {
  const server = await serveWeb();
  const browser = await launch(["--disable-gpu"]);
  const errors = [];
  try {
    const page = await browser.newPage({ viewport: { width: 1280, height: 900 }, acceptDownloads: true });
    page.on("pageerror", (e) => errors.push(e.message));
    await page.goto(server.url + "?steps=2&seconds=2&seed=5&sw=0");
    await ready(page);
    // Written by the native dataset test (tests/common/mocap_tree.rs), which tests/run.sh runs first.
    const bvh = join(root, "target/tmp/page-bvh/cc-base-walk.bvh.gz");
    assert.ok(existsSync(bvh), `${bvh} is missing: run \`cargo test -p salad --test dataset\` first`);

    await t.test("an unreadable file is told and changes nothing", async () => {
      await page.setInputFiles("#bvhFile", { name: "broken.bvh", mimeType: "text/plain", buffer: Buffer.from("HIERARCHY\nROOT x\n{ nonsense") });
      // "Reading broken.bvh…" comes first: wait for the error itself.
      await page.waitForFunction(() => document.getElementById("status").className === "error", null, { timeout: 120_000 });
      assert.match(await page.textContent("#status"), /broken\.bvh.*line/);
      assert.ok(await page.isDisabled("#dlBvh"), "no motion was shown");
    });

    await t.test("a BVH opens as the source and exports again", async () => {
      await page.setInputFiles("#bvhFile", bvh);
      await statusIs(page, /^Opened cc-base-walk/);
      assert.ok(await page.isEnabled("#editBtn"));
      assert.match(await page.textContent("#status"), /^Opened cc-base-walk\.bvh\.gz: [23]\.\d s at 20 fps/);
      assert.match(await page.textContent("#sourceTitle"), /Your motion: cc-base-walk/);
      assert.equal(await page.inputValue("#editKind"), "inpaint");
      const back = parseBvh(await downloadText(page, "#dlBvh"));
      assert.equal(back.joints, 22);
      assert.ok(back.frames >= 55 && back.frames <= 60, `${back.frames} frames`);
      assert.doesNotMatch(page.url(), /prompt=/, "the share link does not claim a prompt");
    });

    await t.test("an attention edit of a capture, by DDIM inversion under the prompt box", async () => {
      await page.fill("#prompt", "");
      await page.selectOption("#editKind", "mirror");
      await page.click("#editBtn");
      await statusIs(page, /Describe the motion/);
      assert.equal(await page.getAttribute("#status", "class"), "error");
      await page.fill("#prompt", "a person walks forward");
      await page.selectOption("#mirrorMode", "all");
      await page.click("#editBtn");
      await statusIs(page, /^Edited the motion by DDIM inversion/);
      assert.match(await page.textContent("#editedTitle"), /mirrored all/);
      const src = JSON.parse(await downloadText(page, "#dlJson"));
      assert.ok(Math.abs(src.frames - 56) <= 4, `the capture's length: ${src.frames} frames`);
    });

    await t.test("keep the legs and regenerate the rest", async () => {
      await page.selectOption("#editKind", "inpaint");
      await page.fill("#inpaintPrompt", "a person waves with both hands");
      await page.click("#editBtn");
      await statusIs(page, /^Inpainted/);
      assert.match(await page.textContent("#status"), /^Inpainted .*root, left_leg, right_leg/);
      const src = JSON.parse(await downloadText(page, "#dlJson"));
      const out = JSON.parse(await downloadText(page, "#dlEditJson"));
      assert.equal(out.frames, Math.floor(src.frames / 4) * 4);
      // An empty keep set is an error of the model, in words.
      for (const box of await page.locator("#keepParts input").all()) await box.uncheck();
      // A tap on the figure keeps its part.
      await page.click("#play"); // the figure holds still between the taps
      await page.locator("#sceneA").scrollIntoViewIfNeeded();
      const c = await page.locator("#sceneA").boundingBox();
      // The camera follows the root, so the spine's joints cross the view's vertical centre line.
      let at = null;
      for (let y = c.y + 10; y < c.y + c.height && !at; y += 15) {
        await page.mouse.click(c.x + c.width / 2, y);
        if (/: kept \(tap the figure/.test(await page.textContent("#status"))) at = y;
      }
      assert.ok(at, "a tap on the figure picks a part");
      assert.equal(await page.locator("#keepParts input:checked").count(), 1, "one part chosen");
      await page.mouse.click(c.x + c.width / 2, at);
      assert.equal(await page.locator("#keepParts input:checked").count(), 0, "a second tap lets it go");
      await page.click("#play");
      await page.click("#editBtn");
      await page.waitForFunction(() => document.getElementById("status").className === "error", null, { timeout: 120_000 });
      assert.match(await page.textContent("#status"), /kept/i);
    });

    await t.test("the kept seconds are set from the playhead and shown on the bar", async () => {
      await page.click("#play"); // pause
      const seek = (f) => page.evaluate((f) => { const s = document.getElementById("scrub"); s.value = String(f); s.dispatchEvent(new Event("input")); }, f);
      await seek(9);
      await page.click("#keepFromHere");
      assert.equal(await page.inputValue("#keepFrom"), "0.4", "frame 9 rounds to the latent's step at 0.4 s");
      await seek(30);
      await page.click("#keepToHere");
      assert.equal(await page.inputValue("#keepTo"), "1.6");
      assert.match(await page.getAttribute("#scrub", "style"), /linear-gradient/);
      assert.match(await page.getAttribute("#scrub", "aria-valuetext"), /kept 0\.4 to 1\.6 s/);
      await page.click("#editBtn");
      await statusIs(page, /^Inpainted/);
      assert.match(await page.textContent("#status"), /0\.4-1\.6 s/);
      await page.click("#keepClear");
      assert.equal(await page.inputValue("#keepFrom"), "");
      assert.doesNotMatch((await page.getAttribute("#scrub", "style")) || "", /gradient/);
      await page.click("#play");
    });

    await t.test("the exact mirror", async () => {
      await page.selectOption("#editKind", "reflect");
      await page.click("#editBtn");
      await statusIs(page, /^Mirrored exactly/);
      const src = JSON.parse(await downloadText(page, "#dlJson"));
      const out = JSON.parse(await downloadText(page, "#dlEditJson"));
      // Left and right swap: the mirror's left wrist (20) is the source's right wrist (21), x negated.
      const [a, b] = [src.joints[10][21], out.joints[10][20]];
      assert.ok(Math.abs(a[0] + b[0]) < 1e-3 && Math.abs(a[1] - b[1]) < 1e-3, `${a} vs ${b}`);
    });

    await t.test("touch: two fingers pinch to zoom, one finger turns the view", async () => {
      const shot = () => page.locator("#sceneA").screenshot();
      await page.click("#play"); // hold the frame still
      const before = await shot();
      await page.evaluate(() => {
        const c = document.getElementById("sceneA"), r = c.getBoundingClientRect();
        const ev = (type, id, x, y) => c.dispatchEvent(new PointerEvent(type, {
          pointerId: id, pointerType: "touch", isPrimary: id === 1, clientX: r.left + x, clientY: r.top + y, bubbles: true,
        }));
        ev("pointerdown", 11, 100, 150); ev("pointerdown", 12, 140, 150);
        for (let x = 150; x <= 300; x += 10) ev("pointermove", 12, x, 150);
        ev("pointerup", 12, 300, 150); ev("pointerup", 11, 100, 150);
      });
      assert.ok(Number(await page.getAttribute("#views", "data-zoom")) <= -5, "the fingers spread 7.5 times: zoomed in");
      await page.waitForTimeout(300);
      const zoomed = await shot();
      assert.ok(!before.equals(zoomed), "the view changed");
      await page.evaluate(() => {
        const c = document.getElementById("sceneA"), r = c.getBoundingClientRect();
        const ev = (type, x) => c.dispatchEvent(new PointerEvent(type, { pointerId: 13, pointerType: "touch", isPrimary: true, clientX: r.left + x, clientY: r.top + 150, bubbles: true }));
        ev("pointerdown", 100); for (let x = 110; x <= 250; x += 10) ev("pointermove", x); ev("pointerup", 250);
      });
      await page.waitForTimeout(300);
      assert.ok(!zoomed.equals(await shot()), "one finger turned the view");
      await page.click("#play");
    });

    await t.test("a long motion from a timeline", async () => {
      await page.fill("#timeline", "a person walks | 2\nno seconds here");
      await page.click("#timelineBtn");
      await statusIs(page, /line 2 of the timeline/);
      await page.fill("#timeline", "a person walks forward | 2\n\na person turns around | 2.4");
      await page.click("#timelineBtn");
      await statusIs(page, /^Generated a [\d.]+ s long motion/);
      assert.match(await page.textContent("#status"), /^Generated a 4\.4 s long motion of 2 prompts/);
      assert.match(await page.textContent("#sourceTitle"), /walks forward → a person turns around/);
      await page.click("#generate");
      await statusIs(page, /^Generated [\d.]+ s of motion/);
    });

    await t.test("a motion longer than one window is inpainted whole, in windows", async () => {
      await page.fill("#timeline", "a person walks forward | 6\na person turns around | 6");
      await page.click("#timelineBtn");
      await statusIs(page, /^Generated a 12\.0 s long motion/);
      await page.selectOption("#editKind", "inpaint");
      await page.fill("#inpaintPrompt", "a person jumps");
      await page.fill("#keepFrom", "0");
      await page.fill("#keepTo", "2");
      await page.click("#editBtn");
      await statusIs(page, /^Inpainted/);
      assert.doesNotMatch(await page.textContent("#status"), /first/, "nothing cropped");
      const out = JSON.parse(await downloadText(page, "#dlEditJson"));
      assert.equal(out.frames, 240, "the whole 12 s");
      await page.click("#keepClear");
    });

    await t.test("live: the motion goes on, a new prompt takes over at the next window, stop keeps it", async () => {
      await page.selectOption("#speed", "2");
      await page.fill("#prompt", "a person walks forward");
      await page.click("#liveBtn");
      assert.equal(await page.getAttribute("#liveBtn", "aria-pressed"), "true");
      await statusIs(page, /^Live: window 2 \(“a person walks forward”\)/);
      assert.ok(await page.isDisabled("#generate"), "other runs wait while live");
      assert.ok(await page.isEnabled("#liveBtn"));
      await page.fill("#prompt", "a person runs forward");
      // The window being made when the prompt changed keeps the old one; a later one takes the new.
      await statusIs(page, /^Live: window \d+ \(“a person runs forward”\)/);
      const [, k, secs] = /^Live: window (\d+) .*?, ([\d.]+) s so far/.exec(await page.textContent("#status"));
      assert.ok(Number(k) >= 3, `window ${k}`);
      assert.equal(Number(secs), Number((9.8 + 7.8 * (Number(k) - 1)).toFixed(1)), "each window adds 7.8 s after its 2 s overlap");
      assert.match(await page.textContent("#sourceTitle"), /^Live: a person runs forward/);
      // The playhead keeps moving while the next window is made.
      const t1 = await page.textContent("#time");
      await page.waitForFunction((t) => document.getElementById("time").textContent !== t, t1, { timeout: 30_000 });
      await page.click("#liveBtn");
      await statusIs(page, /^Live stopped after \d+ windows/);
      assert.equal(await page.textContent("#liveBtn"), "Play live");
      assert.ok(await page.isEnabled("#generate"));
      const back = parseBvh(await downloadText(page, "#dlBvh"));
      assert.ok(back.frames >= 196 + 2 * 156, `${back.frames} frames: three windows joined`);
      await page.selectOption("#speed", "1");
    });
    assert.deepEqual(errors, [], "no uncaught errors");
  } finally {
    await browser.close();
    await server.close();
  }
});
