// The npm package's TypeScript types: tests/npm/consumer.ts, which uses every call,
// compiles with `tsc --noEmit --strict` against the built package (target/npm)
// resolved through its package.json "exports" map, as a user's project would.
// And a wrong use is refused, so the check is not vacuous.
import { test } from "node:test";
import assert from "node:assert/strict";
import { execFileSync } from "node:child_process";
import { copyFileSync, mkdirSync, mkdtempSync, rmSync, symlinkSync, writeFileSync } from "node:fs";
import { tmpdir } from "node:os";
import { dirname, join } from "node:path";
import { fileURLToPath } from "node:url";

const root = join(dirname(fileURLToPath(import.meta.url)), "..", "..");
const pkg = process.env.SALAD_NPM_PKG || join(root, "target", "npm");
const tsc = join(root, "tests", "browser", "node_modules", "typescript", "bin", "tsc");

function project(source) {
  const dir = mkdtempSync(join(tmpdir(), "salad-types-"));
  mkdirSync(join(dir, "node_modules"));
  symlinkSync(pkg, join(dir, "node_modules", "salad-web"));
  writeFileSync(join(dir, "tsconfig.json"), JSON.stringify({
    compilerOptions: { strict: true, noEmit: true, target: "es2022", module: "nodenext", moduleResolution: "nodenext", lib: ["es2022", "dom", "esnext.disposable"], skipLibCheck: false },
    files: ["consumer.ts"],
  }));
  if (source) writeFileSync(join(dir, "consumer.ts"), source);
  else copyFileSync(join(root, "tests", "npm", "consumer.ts"), join(dir, "consumer.ts"));
  writeFileSync(join(dir, "package.json"), JSON.stringify({ type: "module" }));
  return dir;
}

function compile(dir) {
  try {
    execFileSync(process.execPath, [tsc, "-p", dir], { encoding: "utf8", stdio: "pipe" });
    return "";
  } catch (e) {
    return (e.stdout || "") + (e.stderr || "") || String(e);
  }
}

test("a consumer that uses every call type-checks against the package", () => {
  const dir = project();
  try {
    assert.equal(compile(dir), "", "tsc found no errors");
  } finally {
    rmSync(dir, { recursive: true, force: true });
  }
});

test("a wrong use of the package is a type error", () => {
  const dir = project(`import { Generator } from "salad-web";
const g = await Generator.fromUrl("/model/");
await g.generate({ prompt: "a person walks", frames: "forty" });
await g.edit({ prompt: "a person walks", frames: 40, edit: { kind: "mirror", mode: "sideways" } });
`);
  try {
    const out = compile(dir);
    assert.match(out, /consumer\.ts\(3,.*'string' is not assignable to type 'number'/);
    assert.match(out, /consumer\.ts\(4,.*"sideways"/);
  } finally {
    rmSync(dir, { recursive: true, force: true });
  }
});
