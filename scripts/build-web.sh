#!/usr/bin/env bash
# Builds the browser product:
#   web/pkg     the model's wasm module (cargo for wasm32, then wasm-bindgen --target web)
#               with salad-web/worker's two files, and the page's own module
#               (salad_view*: the renderer and the exports, without the model)
#   target/npm  the npm package: the same module, its entries (index.js for browsers and
#               bundlers, node.mjs for Node), types, package.json with an exports map, README
#   web/shell.js the files the page's service worker (web/sw.js) keeps, and their version
#   web/model   the model bundle served beside the page: the shipped weights
#               (weights/, half precision) with the text encoder, or a copy of
#               $SALAD_MODEL if set (e.g. build/model-random); never committed
# SALAD_WASM_PROFILE=--dev for a quicker unoptimised build (CI); default --release.
# Serve with: python3 -m http.server -d web 8080   (then open http://localhost:8080/)
set -euo pipefail
cd "$(dirname "$0")/.."
profile=${SALAD_WASM_PROFILE:---release}
command -v wasm-bindgen >/dev/null || { echo "wasm-bindgen is missing: bash scripts/install-tools.sh" >&2; exit 1; }
case "$profile" in
  --release) cargo_profile=(--release); out=release ;;
  --dev) cargo_profile=(); out=debug ;;
  *) echo "SALAD_WASM_PROFILE must be --release or --dev, not $profile" >&2; exit 1 ;;
esac

# The cdylib for wasm32, then its JavaScript bindings (no wasm-opt: see crate/Cargo.toml).
echo "== wasm ($profile)"
cargo build -p salad --lib --target wasm32-unknown-unknown --no-default-features ${cargo_profile[@]+"${cargo_profile[@]}"}
rm -rf web/pkg
wasm-bindgen --target web --out-dir web/pkg --out-name salad "${CARGO_TARGET_DIR:-target}/wasm32-unknown-unknown/$out/salad.wasm"
# The page's module: the same crate without the model (crate/view), so only the workers
# instantiate the model's.
cargo build -p salad-view --target wasm32-unknown-unknown ${cargo_profile[@]+"${cargo_profile[@]}"}
wasm-bindgen --target web --out-dir web/pkg --out-name salad_view "${CARGO_TARGET_DIR:-target}/wasm32-unknown-unknown/$out/salad_view.wasm"
cp web/npm/worker.js web/npm/worker-client.js web/npm/worker-client.d.ts web/pkg/

# The package is the page's module plus its entries. The web target's glue finds
# salad_bg.wasm with new URL(…, import.meta.url), which Vite, webpack 5 and
# Parcel follow; Node reads the file from disk (node.mjs).
echo "== npm package -> target/npm"
rm -rf target/npm
mkdir -p target/npm
cp -r web/pkg/. target/npm/
rm -f target/npm/salad_view*
cp web/npm/README.md web/npm/index.js web/npm/index.d.ts web/npm/node.mjs target/npm/
node -e '
const fs = require("fs");
const version = /^version = "(.*)"/m.exec(fs.readFileSync("crate/Cargo.toml", "utf8"))[1];
const files = fs.readdirSync("target/npm").filter((f) => !["README.md", "package.json"].includes(f)).sort();
const j = {
  name: "salad-web", version, type: "module",
  description: "SALAD text-to-motion generation and editing in the browser (WebGPU or CPU), in Rust/WebAssembly",
  license: "MIT OR Apache-2.0",
  exports: {
    ".": { types: "./index.d.ts", node: "./node.mjs", default: "./index.js" },
    "./worker": { types: "./worker-client.d.ts", default: "./worker-client.js" },
    "./package.json": "./package.json",
  },
  types: "./index.d.ts",
  files: files.map((f) => fs.statSync("target/npm/" + f).isDirectory() ? f + "/" : f),
  sideEffects: ["./index.js", "./node.mjs", "./salad.js", "./snippets/*"],
};
fs.writeFileSync("target/npm/package.json", JSON.stringify(j, null, 2) + "\n");'

if [ -n "${SALAD_MODEL:-}" ]; then
  echo "== model bundle -> web/model (a copy of $SALAD_MODEL)"
  [ -f "$SALAD_MODEL/model.json" ] || { echo "no model bundle at $SALAD_MODEL: cargo run --release -p salad -- init-model --out $SALAD_MODEL" >&2; exit 1; }
  rm -rf web/model
  mkdir -p web/model
  cp "$SALAD_MODEL"/* web/model/
else
  echo "== model bundle -> web/model (the shipped weights in weights/)"
  [ -f build/text-encoder/model.safetensors ] || bash scripts/text-encoder/setup.sh
  rm -rf web/model
  cargo run --release -q -p salad -- bundle --out web/model --description "$(head -1 weights/DESCRIPTION)"
fi
echo "== web/shell.js (what the service worker keeps, and its version)"
node -e '
const fs = require("fs"), path = require("path"), crypto = require("crypto");
const walk = (d) => fs.readdirSync(d, { withFileTypes: true }).flatMap((e) => e.isDirectory() ? walk(path.join(d, e.name)) : [path.join(d, e.name)]);
const files = ["index.html", "app.js", "live.js", "style.css", ...walk("web/pkg").map((f) => path.relative("web", f)).filter((f) => !f.endsWith(".d.ts")).sort()];
const h = crypto.createHash("sha256");
for (const f of files) { h.update(f + "\0"); h.update(fs.readFileSync(path.join("web", f))); }
const shell = { version: h.digest("hex").slice(0, 16), files: ["./", ...files.filter((f) => f !== "index.html")] };
fs.writeFileSync("web/shell.js", "// Written by scripts/build-web.sh: the files web/sw.js keeps, and their version.\nself.SHELL = " + JSON.stringify(shell, null, 1) + ";\n");'
ls -la web/pkg web/model | sed 's/^/  /'
echo "serve: python3 -m http.server -d web 8080"
