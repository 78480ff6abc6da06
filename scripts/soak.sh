#!/usr/bin/env bash
# The soak with faults (not in the test command): the daemon for MINUTES (default 30) on a
# looped, real-time replay of a rendered hw_sim scene, a camera fault every minute in turn
# (stall, corrupt frames, resolution change, unplug, stop), 16 Modbus clients polling. Prints
# resident memory growth after the first minute, the longest the heartbeat stood still, each
# fault's error code and its clearing, Modbus errors and panics; exit 0 when all meet the
# goals (examples/soak.rs). Usage: scripts/soak.sh [MINUTES]
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/setup.sh
minutes=${1:-30}
cargo build --release --workspace -q --examples
out=out/soak
mkdir -p "$out"
[ -f "$out/gear20.obj" ] || ./target/release/hw-sim gear --teeth 20 --module 1 --width 8 --bore 5 --out "$out/gear20.obj"
[ -f "$out/slow/scenario.json" ] || ./target/release/hw-sim render --mesh "$out/gear20.obj" --scenario slow --frames 300 --seed 1 --out "$out/slow"
RUST_LOG=${RUST_LOG:-warn} ./target/release/examples/soak "$out/slow/test/000001" "$out/gear20.obj" "$minutes"
