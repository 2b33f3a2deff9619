// The package's Node entry (package.json "exports" → "node"): Node has no fetch of
// file URLs, so the wasm module is read from disk. Node 18 or later, no flags.
import { readFile } from "node:fs/promises";
import init from "./salad.js";
await init({ module_or_path: await readFile(new URL("./salad_bg.wasm", import.meta.url)) });
export * from "./salad.js";
