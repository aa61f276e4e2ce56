#!/usr/bin/env bash
# The main job: builds (release) and runs the seeded three-camera simulation on the default
# scenario, printing the paper's table. Extra arguments go to `sim-net run`.
set -euo pipefail
cd "$(dirname "$0")/.."
eval "$(./scripts/setup.sh)"
cargo build --release --locked -p sim-net
exec ./target/release/sim-net run --scenario sim-net/scenarios/default.toml --out out/default "$@"
