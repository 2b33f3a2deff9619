#!/usr/bin/env bash
# The project's test command (see README): rustfmt and clippy, native unit and integration tests,
# then the browser tests (wasm in headless Chromium on the CPU and WebGPU
# backends). SALAD_BROWSER=0 skips the browser tests (scripts/install-tools.sh
# installs their tools unless it is 0 too); then the npm package's tests and the
# page's end-to-end tests (SALAD_PAGE_TESTS=0 skips those).
# SALAD_BENCH=1 adds the browser benchmark.
# Every runner must report executed tests; one that runs none fails the script.
set -euo pipefail
cd "$(dirname "$0")/.."
count() { { grep -Eo "$2" "$1" || true; } | grep -Eo '[0-9]+' | awk '{s+=$1} END {print s+0}'; }
need() { [ "$1" -ge "$2" ] || { echo "$3: $1 passed, expected at least $2" >&2; exit 1; }; }
# Each stage's header says how long the run has taken so far (CI's time limit).
stage() { echo "== $* [$((SECONDS / 60)) min $((SECONDS % 60)) s]"; }

stage "formatting and lints"
cargo fmt --all --check
# With the GPU backend of the native commands (`--features gpu`, `--backend wgpu`), so one
# check of the dependencies covers both (a separate `cargo check --features gpu` checked burn twice).
cargo clippy --workspace --all-targets --features salad/gpu -- -D warnings

# The test build first: it builds the command line too, with the features the
# tests resolve (a separate `cargo run` would build burn a second time).
stage "native test build"
cargo test --workspace --no-run
salad() { target/debug/salad "$@"; }
stage "dataset and an untrained bundle (the native fixture of the browser tests)"
[ -f data/mocap/labels.tsv ] || salad build-dataset > /tmp/salad-build-dataset.log
salad init-model --out build/model-random

stage "native tests"
cargo test --workspace --no-fail-fast 2>&1 | tee /tmp/salad-native-tests.log
grep -q 'test result: FAILED' /tmp/salad-native-tests.log && { echo "native tests failed" >&2; exit 1; }
need "$(count /tmp/salad-native-tests.log 'test result: ok\. [0-9]+ passed')" 100 "native tests"
if [ "${SALAD_BROWSER:-1}" = 0 ]; then
  echo "native suites passed (SALAD_BROWSER=0: the wasm tests in headless Chromium were not run)"
  exit 0
fi

stage "lints of the browser build (wasm32: the wasm API and the renderer)"
cargo clippy -p salad --lib --target wasm32-unknown-unknown --no-default-features -- -D warnings
# The page's own module (salad's `view` feature: the renderer and the exports).
cargo clippy -p salad-view --target wasm32-unknown-unknown -- -D warnings

stage "browser tests (wasm-bindgen-test in headless Chromium, CPU and WebGPU)"
port=8089
python3 tests/browser/serve.py $port . &
server=$!
trap 'kill $server 2>/dev/null || true' EXIT
# Another server on the port would serve another tree's bundle to the parity tests.
sleep 1
kill -0 $server 2>/dev/null || { echo "the test server could not start on port $port (is it in use?)" >&2; exit 1; }
# SwiftShader gives headless Chromium a WebGPU adapter (--enable-unsafe-webgpu):
# the WebGPU parity test must run, not skip.
# The tests run in a dedicated worker (tests/browser/main.rs), as the page's model does.
# wasm-bindgen-test-runner (from wasm-bindgen-cli) runs the wasm32 test binary through chromedriver, headless.
SALAD_EXPECT_WEBGPU=1 WASM_BINDGEN_TEST_WEBDRIVER_JSON="$PWD/tests/browser/webdriver.json" \
  WASM_BINDGEN_TEST_TIMEOUT=1200 SALAD_TEST_SERVER="http://127.0.0.1:$port/" \
  CARGO_TARGET_WASM32_UNKNOWN_UNKNOWN_RUNNER=wasm-bindgen-test-runner CHROMEDRIVER="$(command -v chromedriver)" \
  cargo test -p salad --target wasm32-unknown-unknown --no-default-features --test browser 2>&1 | tee /tmp/salad-browser-tests.log
need "$(count /tmp/salad-browser-tests.log 'test result: ok\. [0-9]+ passed')" 6 "browser tests"

if [ "${SALAD_PAGE_TESTS:-1}" = 0 ]; then
  echo "native and browser suites passed (SALAD_PAGE_TESTS=0: the npm and page tests were not run)"
  exit 0
fi

# The dev build shares the browser tests' compiled dependencies.
stage "page and npm package (dev build, untrained bundle)"
SALAD_WASM_PROFILE=--dev SALAD_MODEL=build/model-random bash scripts/build-web.sh

# playwright-core, axe-core, the Khronos glTF Validator and three.js (tests/browser/package.json).
for p in playwright-core axe-core gltf-validator three; do
  [ -d "tests/browser/node_modules/$p" ] || { npm ci --prefix tests/browser --no-audit --no-fund; break; }
done

# In Node through the exports map (no flags), the types under tsc, a Vite build in Chromium.
stage "npm package tests (Node $(node --version))"
node --test tests/npm/ 2>&1 | tee /tmp/salad-npm-tests.log
need "$(count /tmp/salad-npm-tests.log '^# pass [0-9]+')" 8 "npm package tests"

# The page: generate, edit, downloads, axe-core, keyboard, phone width, the page fixes,
# offline from the caches, a new bundle replacing the cached one, share links with bad values.
stage "page end-to-end tests (playwright-core, /usr/bin/chromium)"
node --test tests/browser/e2e.test.mjs 2>&1 | tee /tmp/salad-e2e-tests.log
need "$(count /tmp/salad-e2e-tests.log '^# pass [0-9]+')" 19 "page tests"
echo "screenshots: target/e2e/page.png, target/e2e/page-390.png"

if [ "${SALAD_BENCH:-0}" = 1 ]; then
  stage "benchmark (release build of the page)"
  bash scripts/build-web.sh
  node tests/browser/bench.mjs cpu=web cpu-one-worker=web?workers=1 webgpu=web?backend=webgpu | tee target/e2e/bench.json
fi
echo "all suites passed in $((SECONDS / 60)) min $((SECONDS % 60)) s"
