#!/usr/bin/env bash
# The main job: the daemon on the simulated camera. It makes a 20-tooth gear with the hardware
# simulator, renders a slow-motion scene of it (a BOP dataset under out/demo), and runs
# `superpose run --config config/demo.toml`: the scene replayed in real time and looped as the
# camera, the config's click enrolls the part, Modbus TCP on 127.0.0.1:5020. Stop with Ctrl-C.
# Read it from another shell with `./target/release/hw-sim plc --addr 127.0.0.1:5020` or any
# Modbus client (docs/registers.md).
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/setup.sh

cargo build --release --workspace
out=out/demo
mkdir -p "$out"
./target/release/hw-sim gear --teeth 20 --module 1 --width 8 --bore 5 --out "$out/gear20.obj"
./target/release/superpose mesh-info "$out/gear20.obj"
./target/release/hw-sim render --mesh "$out/gear20.obj" --scenario slow --frames 300 --seed 1 --out "$out/slow"
./target/release/superpose scene-info "$out/slow/test/000001"
exec ./target/release/superpose run --config config/demo.toml "$@"
