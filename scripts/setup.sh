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
# crate's bindings (V4L2 capture), chromium and chromium-driver for the web page's browser
# test (tests/web.rs), mosquitto and mosquitto-clients for the MQTT test (tests/mqtt.rs) and
# the fleet example. Listed here so one place installs them.
DEB_PACKAGES=(systemd libclang-dev chromium chromium-driver mosquitto mosquitto-clients)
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

# Real external clients for the tests, from PyPI, in a venv inside the repository (ignored by
# git): pymodbus (a Modbus client), selenium (drives Chromium through chromium-driver),
# prometheus-client (its parser reads /metrics) and asyncua (an OPC UA client). Tests find it
# at .venv/bin/python (or $SUPERPOSE_PYTHON).
PY_PACKAGES=(pymodbus==3.8.6 selenium==4.40.0 prometheus-client==0.26.0 asyncua==2.1.0)
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
if ! "$here/.venv/bin/python" - "${PY_PACKAGES[@]}" 2>/dev/null <<'PY'
import sys
from importlib.metadata import version
sys.exit(any(version(n) != v for n, v in (p.split("==") for p in sys.argv[1:])))
PY
then
    python3 -m venv "$here/.venv"
    "$here/.venv/bin/pip" install --quiet --disable-pip-version-check "${PY_PACKAGES[@]}"
fi

# The ONNX Runtime library for the learned backends and their tests, from the onnxruntime PyPI
# wheel (scripts/fetch_onnxruntime.sh; cached under .cache/). ORT_DYLIB_PATH points at it.
if [ -z "${ORT_DYLIB_PATH:-}" ]; then
    ORT_DYLIB_PATH="$("$here/scripts/fetch_onnxruntime.sh" cpu)"
    export ORT_DYLIB_PATH
fi
