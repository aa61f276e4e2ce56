#!/usr/bin/env bash
# scripts/edge-eval.sh SCENARIO CAMERA [--roi] [--track-offset M] [--detector yolo|motion]
#                      [--duration S] [--width PX --height PX] [--min-span PX]
#
# The edge node against a rendered camera: renders CAMERA of SCENARIO (a name under
# sim-net/scenarios/, e.g. render-pinhole, or a path to a .toml) with `sim-net render`, runs
# `edge-node run --dry-run` on the video with the camera's own lens (FOV-linear or distorted
# pinhole, from the render's <ID>-camera.json) and the committed YOLO-OBB model, evaluates the
# observations against the render's truth and prints, as its last line, one JSON object:
# detection_rate, center_err_median_px, roll_err_median_deg, pitch_abs_err_median_deg, fps
# (frames processed per second of the edge run, wall clock, release build), and counts.
# --roi: the closed-loop ROI (320 crops with models/drone-obb-320.onnx, full scans with the 640
# model), fed by the tilt filter's track of the same flight from `sim-net run` (all the
# scenario's cameras, simulated detections), known 0.1 s late; --track-offset M moves that
# track M metres east (a wrong track, to see the fallback); the JSON gains frames_roi,
# roi_refutations, full_scans and the mean detector time of a crop and of a full scan.
# --min-span: drones spanning fewer pixels are not counted as visible (default 16; 0 counts
# every visible drone).
# Files are left in out/edge-eval/<scenario>-<camera>[-roi[-offsetM]]/.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ $# -lt 2 ]; then
    sed -n '2,19p' "$0" | sed 's/^# \{0,1\}//' >&2
    exit 2
fi
scenario=$1
camera=$2
shift 2
detector=yolo
duration=20
roi=0
offset=0
width=640
height=360
min_span=16
while [ $# -gt 0 ]; do
    case $1 in
        --roi) roi=1 ;;
        --track-offset) offset=$2; shift ;;
        --detector) detector=$2; shift ;;
        --duration) duration=$2; shift ;;
        --width) width=$2; shift ;;
        --height) height=$2; shift ;;
        --min-span) min_span=$2; shift ;;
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
if [ "$roi" = 1 ]; then
    out=$out-roi
    [ "$offset" = 0 ] || out=$out-offset$offset
fi
rm -rf "$out"
mkdir -p "$out"
./target/release/sim-net render --scenario "$file" --camera "$camera" --out "$out" \
    --duration "$duration" --width "$width" --height "$height" >&2
json=$out/$camera-camera.json
cfg=$out/$camera-edge.toml
roi_args=()
track_args=()
if [ "$roi" = 1 ]; then
    [ "$detector" = yolo ] || { echo "edge-eval: --roi needs the yolo detector" >&2; exit 2; }
    roi_args=(--roi-model models/drone-obb-320.onnx)
    # The fused track of the same flight (same scenario, seed and duration: simulate()'s
    # trajectory, which the render draws), east-shifted by --track-offset.
    ./target/release/sim-net run --scenario "$file" --duration "$duration" --out "$out/run" \
        > "$out/run.log" 2>&1
    awk -F, -v OFS=, -v CONVFMT=%.12g -v d="$offset" 'NR > 1 { $3 = $3 + d; $13 = $13 + d } { print }' \
        "$out/run/estimates-tilt.csv" > "$out/track.csv"
    track_args=(--track-csv "$out/track.csv" --track-delay 0.1)
fi
./target/release/edge-node render-config --camera-json "$json" --detector "$detector" \
    --out "$cfg" "${roi_args[@]}"
obs=$out/$camera-obs.csv
start=$(date +%s.%N)
./target/release/edge-node run --dry-run --config "$cfg" --observations-out "$obs" \
    "${track_args[@]}" > "$out/dry-run.jsonl" 2> "$out/edge.log"
end=$(date +%s.%N)
frames=$(sed -n 's/.*processed \([0-9]*\) frames.*/\1/p' "$out/edge.log" | tail -1)
fps=$(awk -v n="${frames:-0}" -v a="$start" -v b="$end" \
    'BEGIN { d = b - a; if (d <= 0) d = 1e-9; printf "%.2f", n / d }')
result=$(./target/release/edge-node evaluate --camera-json "$json" \
    --truth "$out/$camera-truth.csv" --observations "$obs" --json --fps "$fps" \
    --min-span "$min_span")
if [ "$roi" = 1 ]; then
    line=$(grep ' roi: ' "$out/edge.log" | tail -1)
    cropped=$(sed -n 's/.* roi: \([0-9]*\) frames cropped.*/\1/p' <<< "$line")
    refuted=$(sed -n 's/.*track refuted \([0-9]*\) times.*/\1/p' <<< "$line")
    scans=$(sed -n 's/.*full scans {\(.*\)}, track.*/\1/p' <<< "$line")
    crop_ms=$(sed -n 's/.*detector \([0-9.Na]*\) ms per crop.*/\1/p' <<< "$line")
    full_ms=$(sed -n 's/.*, \([0-9.Na]*\) ms per full scan.*/\1/p' <<< "$line")
    [ "$crop_ms" = NaN ] && crop_ms=null
    [ "$full_ms" = NaN ] && full_ms=null
    result="${result%\}},\"frames_roi\":${cropped:-0},\"roi_refutations\":${refuted:-0},\"full_scans\":{${scans}},\"detect_ms_crop\":${crop_ms:-null},\"detect_ms_full\":${full_ms:-null}}"
fi
echo "$result"
