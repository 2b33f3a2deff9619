#!/usr/bin/env bash
# Work in progress (session 1): the full suite with the browser tests; not yet what CI runs.
# The project's test command (see README): native unit and integration tests,
# then the browser tests (wasm in headless Chromium, CPU and WebGPU), the npm
# package's Node smoke test and the page's end-to-end test.
# Set SALAD_SLOW=1 for the slow suites (long training, full evaluation),
# SALAD_BENCH=1 for the browser benchmark, SALAD_SKIP_BROWSER=1 for native only.
# Every runner must report executed tests; one that runs none fails the script.
set -euo pipefail
cd "$(dirname "$0")/.."
count() { grep -Eo "$2" "$1" | grep -Eo '[0-9]+' | awk '{s+=$1} END {print s+0}'; }

echo "== native tests"
cargo test --workspace --no-fail-fast 2>&1 | tee /tmp/salad-native-tests.log
# Refuse a run that executed nothing.
passed=$(grep -Eo 'test result: ok\. [0-9]+ passed' /tmp/salad-native-tests.log | awk '{s+=$4} END {print s+0}')
echo "native tests passed: $passed"
[ "$passed" -gt 0 ] || { echo "no native test ran" >&2; exit 1; }
[ "${SALAD_SKIP_BROWSER:-0}" = 1 ] && exit 0

[ -f build/model-random/model.json ] || cargo run --release -p salad -- init-model --out build/model-random
[ -f target/browser-fixture/reference.json ] || cargo test -p salad --test browser_reference
export CARGO_TARGET_DIR="$PWD/target/wasm"

echo "== browser tests (wasm-bindgen-test in headless Chromium, CPU and WebGPU)"
port=8089
python3 tests/browser/serve.py $port . &
server=$!
trap 'kill $server 2>/dev/null || true' EXIT
WASM_BINDGEN_USE_BROWSER=1 WASM_BINDGEN_TEST_WEBDRIVER_JSON="$PWD/tests/browser/webdriver.json" \
  WASM_BINDGEN_TEST_TIMEOUT=1200 SALAD_TEST_SERVER="http://127.0.0.1:$port/" \
  wasm-pack test --headless --chrome --mode no-install crate -- --no-default-features --test browser 2>&1 | tee /tmp/salad-browser-tests.log
bpassed=$(count /tmp/salad-browser-tests.log 'test result: ok\. [0-9]+ passed')
echo "browser tests passed: $bpassed"
[ "$bpassed" -ge 5 ] || { echo "the browser tests did not run (expected 5)" >&2; exit 1; }

echo "== page and npm package (dev build)"
SALAD_WASM_PROFILE=--dev bash scripts/build-web.sh

echo "== npm smoke test (Node $(node --version), bundler target)"
node --experimental-wasm-modules --test tests/npm/ 2>&1 | tee /tmp/salad-npm-tests.log
npassed=$(count /tmp/salad-npm-tests.log '^# pass [0-9]+')
echo "npm tests passed: $npassed"
[ "$npassed" -ge 1 ] || { echo "the npm smoke test did not run" >&2; exit 1; }

echo "== page end-to-end test (playwright-core, /usr/bin/chromium)"
[ -d tests/browser/node_modules/playwright-core ] || npm install --prefix tests/browser --no-audit --no-fund
node --test tests/browser/e2e.test.mjs 2>&1 | tee /tmp/salad-e2e-tests.log
epassed=$(count /tmp/salad-e2e-tests.log '^# pass [0-9]+')
echo "e2e tests passed: $epassed (screenshot: target/e2e/page.png)"
[ "$epassed" -ge 1 ] || { echo "the page test did not run" >&2; exit 1; }

if [ "${SALAD_BENCH:-0}" = 1 ]; then
  echo "== benchmark (release build of the page)"
  bash scripts/build-web.sh
  node tests/browser/bench.mjs cpu webgpu | tee target/e2e/bench.json
fi
