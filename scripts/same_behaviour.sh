#!/usr/bin/env bash
# Checks that a refactor changed no behaviour: renders hw_sim scenes once, runs `superpose eval`
# with the build in BASE (a target/release folder of the earlier commit) and with this tree's,
# in gt-mask and click modes, and compares the reports (latencies and timings left out) and
# the BOP results (the time column left out) run by run; report keys only one build writes
# are not compared. Prints one line per run with both builds' numbers; exits 1 on a difference.
# Usage: scripts/same_behaviour.sh BASE_RELEASE_DIR [FRAMES]
#   e.g. git worktree add /tmp/base HEAD~3 && (cd /tmp/base && cargo build --release)
#        scripts/same_behaviour.sh /tmp/base/target/release
set -euo pipefail
cd "$(dirname "$0")/.."
base=${1:?usage: scripts/same_behaviour.sh BASE_RELEASE_DIR [FRAMES]}
frames=${2:-90}
data=${SUPERPOSE_SHARED_DATA:-../shared/data}
[ -d "$data" ] || data=/work/shared/data
cargo build --release --workspace -q
new=./target/release
out=out/same
mkdir -p "$out"
$new/hw-sim gear --teeth 20 --module 1 --width 8 --bore 5 --out "$out/gear20.obj" >/dev/null
$new/hw-sim gear --teeth 32 --module 0.8 --width 6 --bore 4 --hub-diameter 12 --hub-height 4 --out "$out/gear32hub.obj" >/dev/null
runs=${RUNS:-"gear20:static:11 gear20:slow:11 gear20:fast:11 gear20:occlusion:11 gear20:out_of_view:11 gear32hub:fast:5 industreal:occlusion:3"}
status=0
for run in $runs; do
    IFS=: read -r g sc seed <<<"$run"
    case $g in
        industreal) mesh="$data/gear_industreal_isaacgymenvs/industreal_gear_small.obj"; extra=(--symmetry-teeth 20) ;;
        *) mesh="$out/$g.obj"; extra=() ;;
    esac
    dir="$out/${g}_${sc}_$seed"
    [ -f "$dir/scenario.json" ] || $new/hw-sim render --mesh "$mesh" "${extra[@]}" --scenario "$sc" --frames "$frames" --seed "$seed" --out "$dir" >/dev/null 2>&1
    for init in gt-mask click; do
        for who in base new; do
            bin=$base; [ $who = new ] && bin=$new
            $bin/superpose eval --dataset "$dir" --init "$init" --report "$dir/$who-$init.json" --results "$dir/$who-$init.csv" 2>/dev/null &
        done
        wait
        verdict=$(python3 - "$dir" "$init" <<'PY'
import json, sys
d, init = sys.argv[1], sys.argv[2]
def report(who):
    r = json.load(open(f"{d}/{who}-{init}.json"))
    r.pop("latency_ms", None)
    for f in r.get("per_frame", []):
        for k in [k for k in f if "ms" in k and "mm" not in k or k in ("time_s",)]:
            f.pop(k)
    return r
def rows(who):
    return [",".join(l.split(",")[:-1]) for l in open(f"{d}/{who}-{init}.csv")]
a, b = report("base"), report("new")
# Keys the older build does not write yet are not compared.
def common(x, y):
    if isinstance(x, dict) and isinstance(y, dict):
        keys = x.keys() & y.keys()
        return {k: common(x[k], y[k])[0] for k in keys}, {k: common(x[k], y[k])[1] for k in keys}
    if isinstance(x, list) and isinstance(y, list) and len(x) == len(y):
        pairs = [common(u, v) for u, v in zip(x, y)]
        return [p[0] for p in pairs], [p[1] for p in pairs]
    return x, y
a_full, b_full = a, b
a, b = common(a, b)
same = a == b and rows("base") == rows("new")
f = lambda r: "adds %.2f wrong %s false %d losses %d" % (r["adds_accuracy_0.1d"] * 100, r.get("wrong_pose_frames", "-"), r["false_pose_frames"], r["loss_events"])
print(("same" if same else "DIFFERENT") + " | base " + f(a_full) + " | new " + f(b_full))
PY
)
        printf "%-10s %-12s %-5s %-8s %s\n" "$g" "$sc" "$seed" "$init" "$verdict"
        [[ $verdict == same* ]] || status=1
    done
done
exit $status
