#!/usr/bin/env bash
# The daemon under load: `superpose run` on the demo config (the simulated camera at 30 fps),
# 32 Modbus clients polling the result block at 50 Hz for SECONDS (default 60); prints the read
# latency, the capture → publish latency the daemon reports, and the daemon's resident memory.
# Usage: scripts/daemon_load.sh [SECONDS]. Needs the demo scene (scripts/demo.sh makes it).
set -euo pipefail
cd "$(dirname "$0")/.."
seconds=${1:-60}
cargo build --release --workspace -q --examples
[ -f out/demo/slow/scenario.json ] || { echo "run scripts/demo.sh once first (it renders out/demo)" >&2; exit 2; }
./target/release/superpose run --config config/demo.toml --listen 127.0.0.1:5021 2>out/demo/load-daemon.log &
pid=$!
trap 'kill $pid 2>/dev/null || true' EXIT
sleep 2
./target/release/examples/modbus_load 32 50 "$seconds" --addr 127.0.0.1:5021
echo "daemon resident memory: $(grep VmRSS /proc/$pid/status | awk '{print $2/1024 " MB"}') now, peak $(grep VmHWM /proc/$pid/status | awk '{print $2/1024 " MB"}')"
kill -TERM $pid
wait $pid && echo "daemon stopped cleanly (exit 0)"
