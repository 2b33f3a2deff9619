// Browser timings through the real page in headless Chromium (SALAD_BENCH=1 in tests/run.sh):
//   node tests/browser/bench.mjs [LABEL=DIR[?QUERY] ...]      (default: new=web)
// DIR is a built page folder (index.html, pkg/, model/); QUERY is added to the page's
// URL (e.g. workers=1, backend=webgpu). For each, in a fresh browser profile:
//   first visit: open the page with a prompt in its URL (it generates on load, 196
//     frames, 50 steps, CPU backend unless QUERY says otherwise): time to the model
//     being ready, the generation as the page reports it, and the first motion;
//   second visit: open it again in the same profile (its caches warm): the same;
//   again: press Generate once more (a steady-state generation);
//   live: press "Play live" and read how long windows 2-6 (7.8 s of new motion each)
//     took to make while the one before played.
// Several labels in one run compare builds side by side on the same machine.
import { serveWeb, launch } from "./page.mjs";

const specs = (process.argv.slice(2).length ? process.argv.slice(2) : ["new=web"]).map((a) => {
  const [label, rest] = a.includes("=") ? [a.slice(0, a.indexOf("=")), a.slice(a.indexOf("=") + 1)] : [a, a];
  const [dir, query = ""] = rest.split("?");
  return { label, dir, query };
});

const ready = (page) => page.waitForFunction(() => /^backend:|did not load/.test(document.getElementById("backend").textContent) || document.getElementById("status").className === "error", null, { timeout: 600_000 });
const generated = (page) => page.waitForFunction(() => /^Generated/.test(document.getElementById("status").textContent) || document.getElementById("status").className === "error", null, { timeout: 1_800_000 });
// "Generated 9.8 s of motion in 4.2 s." → 4.2
const reported = (text) => Number((/in ([\d.]+) s/.exec(text) || [])[1]);

async function visit(page, url) {
  const t0 = Date.now();
  await page.goto(url);
  await ready(page);
  const tReady = Date.now();
  await generated(page);
  const tDone = Date.now();
  const status = await page.textContent("#status");
  if (!/^Generated/.test(status)) throw new Error(status);
  return { ready_s: (tReady - t0) / 1000, generate_s: reported(status), first_motion_s: (tDone - t0) / 1000, status };
}

const results = [];
for (const { label, dir, query } of specs) {
  const server = await serveWeb(dir);
  const backend = /backend=webgpu/.test(query) ? "webgpu" : "cpu";
  const browser = await launch(backend === "webgpu" ? ["--enable-unsafe-webgpu"] : ["--disable-gpu"]);
  try {
    const context = await browser.newContext({ viewport: { width: 1280, height: 900 } });
    const page = await context.newPage();
    const url = server.url + `?backend=${backend}&steps=50&seconds=9.8&seed=1&prompt=a+person+walks+forward${query ? "&" + query : ""}`;
    const first = await visit(page, url);
    const second = await visit(page, url);
    await page.click("#generate");
    await page.waitForFunction((s) => document.getElementById("status").textContent !== s, second.status);
    await generated(page);
    const again = reported(await page.textContent("#status"));
    // "Live: window 3 (…), 25.4 s so far; the last 7.8 s took 5.2 s to make." → 5.2
    await page.click("#liveBtn");
    const live = [];
    for (let k = 2; k <= 6; k++) {
      await page.waitForFunction((k) => new RegExp(`^Live: window ${k} `).test(document.getElementById("status").textContent) || document.getElementById("status").className === "error", k, { timeout: 600_000 });
      const text = await page.textContent("#status");
      if (!/^Live/.test(text)) throw new Error(text);
      live.push(Number(/took ([\d.]+) s to make/.exec(text)[1]));
    }
    await page.click("#liveBtn");
    results.push({ label, dir, query, backend: await page.textContent("#backend"), first, second, again_generate_s: again, live_window_s: live });
  } catch (e) {
    results.push({ label, dir, query, error: e.message });
  } finally {
    await browser.close();
    await server.close();
  }
}
console.log(JSON.stringify(results, null, 2));
