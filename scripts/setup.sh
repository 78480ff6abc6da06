#!/usr/bin/env bash
# Installs what building and testing superpose needs on a fresh Debian machine with Rust.
# Safe to run again: it only installs what is missing. Sourced by demo.sh and test.sh.
set -euo pipefail

need_cmd() { command -v "$1" >/dev/null 2>&1; }

if ! need_cmd cargo; then
    echo "setup: cargo not found; install Rust (rustup) first" >&2
    exit 1
fi

# Debian packages: systemd for `systemd-analyze` (the unit test). Later stages add libclang-dev for
# v4l and mbpoll for the Modbus tests. Listed here so one place installs them.
DEB_PACKAGES=(systemd)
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
