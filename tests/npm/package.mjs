// The built npm package (target/npm, or $SALAD_NPM_PKG) imported by its name, as a
// user's code does: through package.json's "exports" map, whose "node" condition
// loads the wasm module from disk (no --experimental-wasm-modules).
import { mkdirSync, rmSync, symlinkSync } from "node:fs";
import { dirname, join } from "node:path";
import { fileURLToPath } from "node:url";

const here = dirname(fileURLToPath(import.meta.url));
export const root = join(here, "..", "..");
export const pkg = process.env.SALAD_NPM_PKG || join(root, "target", "npm");

// tests/npm/node_modules/salad-web → the package, where Node and Vite look for it
// from the files here.
export function linkPackage() {
  const link = join(here, "node_modules", "salad-web");
  mkdirSync(dirname(link), { recursive: true });
  rmSync(link, { force: true, recursive: true });
  symlinkSync(pkg, link);
}

export async function loadPackage() {
  linkPackage();
  return import("salad-web");
}
