#!/usr/bin/env bash
# Scores the matcher alone (`superpose eval --match-only`) on the hw_sim scenes of
# scripts/eval_matrix.sh: the reference each gear enrolled by a click on its `static` scene
# (stored under out/eval/<gear>_state, made here when missing) against every frame; prints one
# line per run and keeps the reports as out/eval/<gear>_<scenario>/match_<kind>.json.
# Usage: scripts/match_matrix.sh [classical|onnx] [SCENARIO...]
#   onnx needs the ALIKED + LightGlue export (scripts/export_aliked_lightglue.sh, out/models).
set -euo pipefail
cd "$(dirname "$0")/.."
kind=${1:-onnx}
shift || true
scenarios=${*:-static slow out_of_view clutter}
data=${SUPERPOSE_SHARED_DATA:-../shared/data}
[ -d "$data" ] || data=/work/shared/data
export ORT_DYLIB_PATH=${ORT_DYLIB_PATH:-$(scripts/fetch_onnxruntime.sh)}
SCENARIOS="static $scenarios" scripts/eval_matrix.sh click >/dev/null
out=out/eval
bin=./target/release/superpose
for g in gear20 gear32hub gear17 industreal; do
    case $g in
        industreal) mesh="$(realpath "$data/gear_industreal_isaacgymenvs/industreal_gear_small.obj")" ;;
        *) mesh="$(realpath "$out/$g.obj")" ;;
    esac
    [ -f "$out/${g}_state/reference.json" ] ||
        $bin eval --dataset "$out/${g}_static" --init click --state "$out/${g}_state" >/dev/null 2>&1
    cfg="$out/match_${g}_$kind.toml"
    {
        printf '[camera]\nsource = "bop"\ndataset = "%s"\n\n[object]\nmesh = "%s"\n\n[pipeline]\n' \
            "$(realpath "$out/${g}_static")" "$mesh"
        if [ "$kind" = onnx ]; then
            printf 'matcher = "onnx"\nmatcher_extractor = "%s"\nmatcher_lightglue = "%s"\n' \
                "$(realpath out/models/aliked-n16.onnx)" "$(realpath out/models/aliked_lightglue.onnx)"
        fi
    } > "$cfg"
    for sc in $scenarios; do
        $bin eval --config "$cfg" --dataset "$out/${g}_$sc" --state "$out/${g}_state" --match-only \
            --report "$out/${g}_$sc/match_$kind.json" 2>&1 | grep "match-only" | sed "s/^/$g $sc: /"
    done
done
