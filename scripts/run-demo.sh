#!/usr/bin/env bash
# The main job: builds (release) and runs the full simulated three-camera system over Zenoh on
# this machine — two fusion-center processes (tilt and baseline) and three impaired virtual
# cameras on loopback — then prints the paper's table, loss accounting and latencies.
# Extra arguments go to `sim-net demo` (e.g. --duration 60 --speed 8).
set -euo pipefail
cd "$(dirname "$0")/.."
eval "$(./scripts/setup.sh)"
cargo build --release --locked -p sim-net -p fusion-center
exec ./target/release/sim-net demo --out out/demo "$@"
