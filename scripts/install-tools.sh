#!/usr/bin/env bash
# Installs what the tests need on a fresh machine; skips what is already there.
set -euo pipefail
echo "== tools"
rustc --version
cargo --version
