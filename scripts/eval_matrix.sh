#!/usr/bin/env bash
# Renders hw_sim scenes and runs `superpose eval` on each; prints one line per run and keeps
# the reports under out/eval/. Usage: scripts/eval_matrix.sh [INIT] [FRAMES]
#   INIT   gt-mask (default) | click | reference
#   FRAMES frames per scene (default 90)
# Gears: the 20-tooth gear the defaults were tuned on (seed 11), a 32-tooth gear with a hub and
# a 17-tooth gear on other seeds, and the real IndustReal gear from ../shared/data.
set -euo pipefail
cd "$(dirname "$0")/.."
init=${1:-gt-mask}
frames=${2:-90}
data=${SUPERPOSE_SHARED_DATA:-../shared/data}
[ -d "$data" ] || data=/work/shared/data
cargo build --release --workspace -q
out=out/eval
mkdir -p "$out"
bin=./target/release
$bin/hw-sim gear --teeth 20 --module 1 --width 8 --bore 5 --out "$out/gear20.obj" >/dev/null
$bin/hw-sim gear --teeth 32 --module 0.8 --width 6 --bore 4 --hub-diameter 12 --hub-height 4 --out "$out/gear32hub.obj" >/dev/null
$bin/hw-sim gear --teeth 17 --module 1.25 --width 7 --bore 6 --out "$out/gear17.obj" >/dev/null
declare -A seed=( [gear20]=11 [gear32hub]=5 [gear17]=23 [industreal]=3 )
scenarios=${SCENARIOS:-static slow fast noise occlusion}
printf "%-11s %-10s %6s %6s %6s %6s %6s %5s %5s %7s %7s %5s %5s %5s\n" gear scenario adds sym_add add auc_s losses jumps false track50 reg50 iou seg_iou recov
for g in gear20 gear32hub gear17 industreal; do
    case $g in
        industreal) mesh="$data/gear_industreal_isaacgymenvs/industreal_gear_small.obj"; extra=(--symmetry-teeth 20) ;;
        *) mesh="$out/$g.obj"; extra=() ;;
    esac
    for sc in $scenarios; do
        dir="$out/${g}_${sc}"
        [ -f "$dir/scenario.json" ] || $bin/hw-sim render --mesh "$mesh" "${extra[@]}" --scenario "$sc" --frames "$frames" --seed "${seed[$g]}" --out "$dir" >/dev/null 2>&1
        $bin/superpose eval --dataset "$dir" --init "$init" --report "$dir/report_$init.json" --results "$dir/results_$init.csv" 2>/dev/null
        python3 - "$dir/report_$init.json" "$g" "$sc" <<'PY'
import json, sys
r = json.load(open(sys.argv[1])); l = r["latency_ms"]
f = lambda k: r[k] * 100
iou = r["mean_iou"] if r["mean_iou"] is not None else -1
rec = r["max_frames_to_recover"] if r["max_frames_to_recover"] is not None else -1
sio = r.get("segmenter_iou") or -1
print("%-11s %-10s %6.2f %6.2f %6.2f %6.3f %6d %5d %5d %7.2f %7.1f %5.3f %5.3f %5d" % (sys.argv[2], sys.argv[3], f("adds_accuracy_0.1d"), f("sym_add_accuracy_0.1d"), f("add_accuracy_0.1d"), r["auc_adds"], r["loss_events"], r["symmetry_jumps"], r["false_pose_frames"], l["track"]["p50"] or -1, l["register"]["p50"] or -1, iou, sio, rec))
PY
    done
done
