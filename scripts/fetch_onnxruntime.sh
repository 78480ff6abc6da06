#!/usr/bin/env bash
# Fetches the ONNX Runtime shared library from its PyPI wheel (no CDN, no GitHub release) and
# prints its path. Usage: scripts/fetch_onnxruntime.sh [cpu|gpu] [DIR]
#   cpu (default): the `onnxruntime` wheel; gpu: `onnxruntime-gpu` (CUDA 12/13, cuDNN 9 from the
#   nvidia-* PyPI packages must be installed beside it for the CUDA provider).
# The library lands in DIR (default .cache/onnxruntime-<kind>-<version>/) once; later runs only
# print the path. Point the config's `[pipeline] onnxruntime` or ORT_DYLIB_PATH at it.
set -euo pipefail
cd "$(dirname "$0")/.."
kind=${1:-cpu}
version=1.31.1
case $kind in
    cpu) package=onnxruntime ;;
    gpu) package=onnxruntime-gpu ;;
    *) echo "fetch_onnxruntime: kind must be cpu or gpu, not $kind" >&2; exit 2 ;;
esac
dir=${2:-.cache/onnxruntime-$kind-$version}
lib="$dir/libonnxruntime.so.$version"
if [ ! -f "$lib" ]; then
    mkdir -p "$dir"
    tmp=$(mktemp -d)
    trap 'rm -rf "$tmp"' EXIT
    py=python3
    [ -x .venv/bin/python ] && py=.venv/bin/python
    "$py" -m pip download --quiet --disable-pip-version-check --no-deps --only-binary=:all: \
        "$package==$version" -d "$tmp" >&2
    wheel=$(ls "$tmp"/*.whl)
    python3 - "$wheel" "$dir" <<'PY'
import sys, zipfile, pathlib
wheel, out = sys.argv[1], pathlib.Path(sys.argv[2])
with zipfile.ZipFile(wheel) as z:
    libs = [n for n in z.namelist() if "/capi/" in n and (n.split("/")[-1].startswith("libonnxruntime"))]
    for n in libs:
        (out / n.split("/")[-1]).write_bytes(z.read(n))
PY
    [ -f "$lib" ] || { echo "fetch_onnxruntime: $lib not in $wheel" >&2; exit 1; }
fi
echo "$(pwd)/$lib"
