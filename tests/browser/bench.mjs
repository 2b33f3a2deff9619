// Time to first motion in headless Chromium through the real page (SALAD_BENCH=1 in tests/run.sh):
//   node tests/browser/bench.mjs [cpu|cpu-flex|webgpu ...]   (cpu = burn-ndarray, cpu-flex = burn-flex)
// For each backend: page load → model ready (download + build; a fresh browser
// profile, so nothing is cached), then one 50-step, 196-frame generation.
import { serveWeb, launch } from "./page.mjs";

const backends = process.argv.slice(2).length ? process.argv.slice(2) : ["cpu", "webgpu"];
const server = await serveWeb();
const results = [];
for (const spec of backends) {
  const [backend, cpu] = spec.split("-");
  const browser = await launch(backend === "webgpu" ? ["--enable-unsafe-webgpu"] : ["--disable-gpu"]);
  try {
    const page = await browser.newPage({ viewport: { width: 1280, height: 900 } });
    const t0 = Date.now();
    await page.goto(server.url + `?backend=${backend}${cpu ? "&cpu=" + cpu : ""}&steps=50&seconds=9.8&seed=1`);
    await page.waitForFunction(() => /^backend:|did not load/.test(document.getElementById("backend").textContent) || document.getElementById("status").className === "error", null, { timeout: 600_000 });
    const tReady = Date.now();
    const info = await page.textContent("#backend");
    if (!info.startsWith("backend:")) { results.push({ backend: spec, error: await page.textContent("#status") }); continue; }
    await page.click("#generate");
    await page.waitForFunction(() => /^Generated/.test(document.getElementById("status").textContent) || document.getElementById("status").className === "error", null, { timeout: 1_800_000 });
    const tDone = Date.now();
    const status = await page.textContent("#status");
    results.push({ backend: spec, info, load_s: (tReady - t0) / 1000, generate_s: (tDone - tReady) / 1000, first_motion_s: (tDone - t0) / 1000, status });
  } finally {
    await browser.close();
  }
}
server.close();
console.log(JSON.stringify(results, null, 2));
