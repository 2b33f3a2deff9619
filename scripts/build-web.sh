#!/usr/bin/env bash
# Builds the browser product:
#   web/pkg     the wasm module for the page (wasm-pack --target web)
#   target/npm  the npm package (wasm-pack --target bundler, package.json, types, README)
#   web/model   the model bundle served beside the page: the shipped weights
#               (weights/, half precision) with the text encoder, or a copy of
#               $SALAD_MODEL if set (e.g. build/model-random); never committed
# SALAD_WASM_PROFILE=--dev for a quicker unoptimised build (CI); default --release.
# Serve with: python3 -m http.server -d web 8080   (then open http://localhost:8080/)
set -euo pipefail
cd "$(dirname "$0")/.."
profile=${SALAD_WASM_PROFILE:---release}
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
ls -la web/pkg web/model | sed 's/^/  /'
echo "serve: python3 -m http.server -d web 8080"
