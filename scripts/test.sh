#!/usr/bin/env bash
# Runs every test of the workspace (debug profile), plus format and lint checks.
# Installs nothing beyond the Rust toolchain the machine already has.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo fmt --all -- --check
cargo clippy --workspace --all-targets --locked -- -D warnings
cargo test --workspace --locked
