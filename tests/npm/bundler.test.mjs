// The npm package in a real bundler: tests/npm/bundler-app imports "salad-web" and
// "salad-web/worker" by name, Vite builds it (its defaults, but an es2022 target
// for the package's top-level await), and the built page runs in headless
// Chromium: a motion from Generator and the same motion from WorkerGenerator in a
// worker Vite bundled, progress, an AbortSignal, an error, exports.
import { test } from "node:test";
import assert from "node:assert/strict";
import { mkdtempSync, rmSync, symlinkSync } from "node:fs";
import { tmpdir } from "node:os";
import { join } from "node:path";
import { pathToFileURL } from "node:url";
import { root, linkPackage } from "./package.mjs";
import { serveWeb, launch } from "../browser/page.mjs";

const deps = join(root, "tests", "browser", "node_modules");
const model = process.env.SALAD_MODEL || join(root, "build", "model-random");

test("a Vite build of a consumer runs in Chromium", { timeout: 600_000 }, async () => {
  const { build } = await import(pathToFileURL(join(deps, "vite", "dist", "node", "index.js")).href);
  const work = mkdtempSync(join(tmpdir(), "salad-vite-"));
  const app = join(root, "tests", "npm", "bundler-app");
  const dist = join(work, "dist");
  // The app's dependency where npm would install it (resolved through its exports map).
  linkPackage();
  let server, browser;
  try {
    await build({
      configFile: false, root: app, logLevel: "warn",
      build: { outDir: dist, emptyOutDir: true, target: "es2022" },
      worker: { format: "es" },
    });
    symlinkSync(model, join(dist, "model"));
    server = await serveWeb(dist);
    browser = await launch(["--disable-gpu"]);
    const page = await browser.newPage();
    const errors = [];
    page.on("pageerror", (e) => errors.push(e.message));
    await page.goto(server.url);
    await page.waitForFunction(() => document.title === "done", null, { timeout: 300_000 });
    const r = await page.evaluate(() => window.result);
    assert.equal(r.error, undefined, r.error);
    assert.deepEqual(r.direct, { frames: 40, bvh: "HIERARCHY", glb: r.direct.glb });
    assert.ok(r.direct.glb > 1000, "a glTF binary");
    assert.equal(r.worker.backend, "cpu");
    assert.deepEqual(r.worker.steps, ["1/2", "2/2"], "progress crosses the worker boundary");
    assert.ok(r.worker.same, "the worker makes the same motion as the page's generator");
    assert.equal(r.aborted, "AbortError");
    assert.deepEqual(r.words, ["a", "person", "waves"]);
    assert.match(r.badRequest, /prompt/i);
    assert.equal(r.after, 40, "the worker's generator is usable after an abort and an error");
    assert.deepEqual(errors, []);
  } finally {
    await browser?.close();
    await server?.close();
    rmSync(work, { recursive: true, force: true });
  }
});
