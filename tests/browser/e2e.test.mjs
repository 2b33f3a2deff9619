// End-to-end test of the page (web/, built by scripts/build-web.sh) in headless Chromium:
//   npm i --prefix tests/browser && node --test tests/browser/e2e.test.mjs
// Loads the page, types a prompt, generates, checks the 3-D view is not blank, runs one
// edit, downloads a BVH and parses it, and saves a screenshot to target/e2e/page.png.
import { test } from "node:test";
import assert from "node:assert/strict";
import { mkdirSync, readFileSync } from "node:fs";
import { join } from "node:path";
import { root, serveWeb, launch } from "./page.mjs";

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
    const out = join(root, "target", "e2e");
    mkdirSync(out, { recursive: true });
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
    await page.screenshot({ path: join(out, "page.png") });
    assert.deepEqual(errors, [], "no errors in the console");
  } finally {
    await browser.close();
    server.close();
  }
});
