#!/usr/bin/env bash
# Runs every test of the workspace (debug profile), plus format and lint checks.
# Installs what the build needs first (scripts/setup.sh: OpenCV and clang from Debian, the
# ONNX Runtime library from its PyPI wheel).
set -euo pipefail
cd "$(dirname "$0")/.."
eval "$(./scripts/setup.sh)"
cargo fmt --all -- --check
cargo clippy --workspace --all-targets --locked -- -D warnings
cargo test --workspace --locked
