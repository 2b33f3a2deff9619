#!/usr/bin/env bash
# The project's test command (see README): native unit and integration tests.
# Set SALAD_SLOW=1 for the slow suites (long training, full evaluation).
set -euo pipefail
cd "$(dirname "$0")/.."
echo "== native tests"
cargo test --workspace --no-fail-fast 2>&1 | tee /tmp/salad-native-tests.log
# Refuse a run that executed nothing.
passed=$(grep -Eo 'test result: ok\. [0-9]+ passed' /tmp/salad-native-tests.log | awk '{s+=$4} END {print s+0}')
echo "native tests passed: $passed"
[ "$passed" -gt 0 ] || { echo "no native test ran" >&2; exit 1; }
