#!/usr/bin/env bash
# Builds the browser product:
#   web/pkg     the wasm module for the page (wasm-pack --target web)
#   target/npm  the npm package (wasm-pack --target bundler, package.json, types, README)
#   web/model   the model bundle served beside the page (a copy of $SALAD_MODEL,
#               build/model-random until trained weights exist; never committed)
# SALAD_WASM_PROFILE=--dev for a quicker unoptimised build (CI); default --release.
# Serve with: python3 -m http.server -d web 8080   (then open http://localhost:8080/)
set -euo pipefail
cd "$(dirname "$0")/.."
profile=${SALAD_WASM_PROFILE:---release}
model=${SALAD_MODEL:-build/model-random}
export CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-$PWD/target/wasm}
command -v wasm-pack >/dev/null || { echo "wasm-pack is missing: bash scripts/install-tools.sh" >&2; exit 1; }

echo "== wasm for the page ($profile)"
wasm-pack build crate "$profile" --mode no-install --target web --out-dir ../web/pkg --out-name salad -- --no-default-features
rm -f web/pkg/.gitignore web/pkg/package.json web/pkg/README.md

echo "== npm package (bundler target)"
wasm-pack build crate "$profile" --mode no-install --target bundler --out-dir ../target/npm --out-name salad -- --no-default-features
node -e '
const fs = require("fs"); const p = "target/npm/package.json"; const j = JSON.parse(fs.readFileSync(p));
j.name = "salad-web"; j.description = "SALAD text-to-motion generation and editing in the browser (WebGPU or CPU), in Rust/WebAssembly";
j.sideEffects = ["./salad.js", "./snippets/*"]; j.type = "module";
fs.writeFileSync(p, JSON.stringify(j, null, 2) + "\n");'
cp web/npm/README.md target/npm/README.md

echo "== model bundle -> web/model (from $model)"
[ -f "$model/model.json" ] || { echo "no model bundle at $model: cargo run --release -p salad -- init-model --out $model" >&2; exit 1; }
rm -rf web/model
mkdir -p web/model
cp "$model"/* web/model/
ls -la web/pkg web/model | sed 's/^/  /'
echo "serve: python3 -m http.server -d web 8080"
