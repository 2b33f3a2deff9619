// Shared helpers: serve web/ on a free port and launch Debian's Chromium.
import { spawn } from "node:child_process";
import { createServer } from "node:net";
import { join, dirname } from "node:path";
import { fileURLToPath } from "node:url";
import { chromium } from "playwright-core";

export const root = join(dirname(fileURLToPath(import.meta.url)), "..", "..");

async function freePort() {
  return new Promise((resolve) => {
    const s = createServer();
    s.listen(0, "127.0.0.1", () => { const p = s.address().port; s.close(() => resolve(p)); });
  });
}

// Serves `dir` (default $SALAD_WEB_DIR or web/) on `port` (default a free one); close()
// resolves once the server is gone.
export async function serveWeb(dir = process.env.SALAD_WEB_DIR || join(root, "web"), port = 0) {
  port = port || (await freePort());
  const proc = spawn("python3", ["-m", "http.server", "-b", "127.0.0.1", "-d", dir, String(port)], { stdio: "ignore" });
  const gone = new Promise((resolve) => proc.once("exit", resolve));
  const url = `http://127.0.0.1:${port}/`;
  for (let i = 0; i < 100; i++) {
    try { if ((await fetch(url)).ok) break; } catch {}
    await new Promise((r) => setTimeout(r, 100));
  }
  return { url, port, close: () => { proc.kill(); return gone; } };
}

export async function launch(extraArgs = []) {
  return chromium.launch({
    executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
    args: ["--no-sandbox", "--disable-quic", "--no-first-run", "--disable-background-networking", "--disable-component-update", "--disable-sync", ...extraArgs],
  });
}
