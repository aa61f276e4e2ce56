#!/usr/bin/env bash
# scripts/edge-eval.sh SCENARIO CAMERA [--roi] [--detector yolo|motion] [--duration S]
#
# The edge node against a rendered camera: renders CAMERA of SCENARIO (a name under
# sim-net/scenarios/, e.g. render-pinhole, or a path to a .toml) with `sim-net render`, runs
# `edge-node run --dry-run` on the video with the camera's own lens (FOV-linear or distorted
# pinhole, from the render's <ID>-camera.json) and the committed YOLO-OBB model, evaluates the
# observations against the render's truth and prints, as its last line, one JSON object:
# detection_rate, center_err_median_px, roll_err_median_deg, pitch_abs_err_median_deg, fps
# (frames processed per second of the edge run, wall clock, release build), and counts.
# Files are left in out/edge-eval/<scenario>-<camera>/.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ $# -lt 2 ]; then
    sed -n '2,10p' "$0" | sed 's/^# \{0,1\}//' >&2
    exit 2
fi
scenario=$1
camera=$2
shift 2
detector=yolo
duration=20
while [ $# -gt 0 ]; do
    case $1 in
        --roi)
            echo "edge-eval: --roi: the closed-loop ROI (issue 12, item 3) is not built yet; run without it" >&2
            exit 2
            ;;
        --detector) detector=$2; shift ;;
        --duration) duration=$2; shift ;;
        *) echo "edge-eval: unknown argument $1" >&2; exit 2 ;;
    esac
    shift
done
case $scenario in
    *.toml) file=$scenario ;;
    *) file=sim-net/scenarios/$scenario.toml ;;
esac
[ -f "$file" ] || { echo "edge-eval: no scenario $file" >&2; exit 2; }
eval "$(./scripts/setup.sh)"
cargo build --release --locked -p sim-net -p edge-node >&2
out=out/edge-eval/$(basename "$file" .toml)-$camera
rm -rf "$out"
mkdir -p "$out"
./target/release/sim-net render --scenario "$file" --camera "$camera" --out "$out" \
    --duration "$duration" >&2
json=$out/$camera-camera.json
cfg=$out/$camera-edge.toml
./target/release/edge-node render-config --camera-json "$json" --detector "$detector" --out "$cfg"
obs=$out/$camera-obs.csv
start=$(date +%s.%N)
./target/release/edge-node run --dry-run --config "$cfg" --observations-out "$obs" \
    > "$out/dry-run.jsonl" 2> "$out/edge.log"
end=$(date +%s.%N)
frames=$(sed -n 's/.*processed \([0-9]*\) frames.*/\1/p' "$out/edge.log" | tail -1)
fps=$(awk -v n="${frames:-0}" -v a="$start" -v b="$end" \
    'BEGIN { d = b - a; if (d <= 0) d = 1e-9; printf "%.2f", n / d }')
./target/release/edge-node evaluate --camera-json "$json" --truth "$out/$camera-truth.csv" \
    --observations "$obs" --json --fps "$fps"
