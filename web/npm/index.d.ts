// The package's types: wasm-bindgen's, written from the Rust signatures and the
// TypeScript section of crate/src/wasm/generator.rs. The module is ready on import.
export * from "./salad.js";
