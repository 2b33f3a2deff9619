// The package's browser entry (package.json "exports" → "default"): the wasm module,
// fetched from beside salad.js (a bundler emits it as an asset), ready on import.
// Top-level await: bundlers need an es2022 target (Vite: build.target "es2022").
import init from "./salad.js";
await init();
export * from "./salad.js";
