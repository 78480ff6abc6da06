#!/usr/bin/env bash
# Installs what building and testing superpose needs on a fresh Debian machine with Rust.
# Safe to run again: it only installs what is missing. Sourced by demo.sh and test.sh.
set -euo pipefail

need_cmd() { command -v "$1" >/dev/null 2>&1; }

if ! need_cmd cargo; then
    echo "setup: cargo not found; install Rust (rustup) first" >&2
    exit 1
fi

# Debian packages: systemd for `systemd-analyze` (the unit test), libclang-dev for the v4l
# crate's bindings (V4L2 capture). Listed here so one place installs them.
DEB_PACKAGES=(systemd libclang-dev)
missing=()
for p in "${DEB_PACKAGES[@]}"; do
    dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
    sudo_cmd=""
    [ "$(id -u)" -ne 0 ] && sudo_cmd="sudo"
    $sudo_cmd apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $sudo_cmd apt-get install -y -qq "${missing[@]}"
fi

# A real external Modbus client for the tests: pymodbus from PyPI, in a venv inside the
# repository (ignored by git). Tests find it at .venv/bin/python (or $SUPERPOSE_PYTHON).
PYMODBUS_VERSION=3.8.6
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
if ! "$here/.venv/bin/python" -c "import pymodbus, sys; sys.exit(pymodbus.__version__ != '$PYMODBUS_VERSION')" 2>/dev/null; then
    python3 -m venv "$here/.venv"
    "$here/.venv/bin/pip" install --quiet --disable-pip-version-check "pymodbus==$PYMODBUS_VERSION"
fi

# The ONNX Runtime library for the learned backends and their tests, from the onnxruntime PyPI
# wheel (scripts/fetch_onnxruntime.sh; cached under .cache/). ORT_DYLIB_PATH points at it.
if [ -z "${ORT_DYLIB_PATH:-}" ]; then
    ORT_DYLIB_PATH="$("$here/scripts/fetch_onnxruntime.sh" cpu)"
    export ORT_DYLIB_PATH
fi
