#!/usr/bin/env bash
# The daemon under load: `superpose run` on the demo config (the simulated camera at 30 fps),
# CLIENTS Modbus clients (default 64) polling the result block at HZ (default 100) for SECONDS
# (default 60); prints the read latency (p50/p99/max), the pipeline's rate and dropped frames in
# the same run, the capture → publish latency the daemon reports, and its resident memory.
# Usage: scripts/daemon_load.sh [SECONDS] [CLIENTS] [HZ]. Needs the demo scene (scripts/demo.sh
# makes it). SUPERPOSE_BIN=PATH runs another build of the daemon under the same load (a
# baseline measured in the same session). REALTIME_PRIORITY=0 runs the server's thread at normal
# priority (default 10, the FIFO class); PHASE_LOCKED=1 has all clients poll in the same
# instant each period (default: spread over the period, as independent PLCs do).
set -euo pipefail
cd "$(dirname "$0")/.."
seconds=${1:-60}
clients=${2:-64}
hz=${3:-100}
cargo build --release --workspace -q --examples
[ -f out/demo/slow/scenario.json ] || { echo "run scripts/demo.sh once first (it renders out/demo)" >&2; exit 2; }
# The demo config, with room for the clients (paths made relative to out/demo).
sed -e 's|"\.\./out/demo/|"|' -e "s/^max_clients = [0-9]*/max_clients = $((clients + 8))/" \
    -e "s/^realtime_priority = [0-9]*/realtime_priority = ${REALTIME_PRIORITY:-10}/" \
    config/demo.toml > out/demo/load.toml
${SUPERPOSE_BIN:-./target/release/superpose} run --config out/demo/load.toml --listen 127.0.0.1:5021 2>out/demo/load-daemon.log &
pid=$!
trap 'kill $pid 2>/dev/null || true' EXIT
sleep 2
nice -n "${CLIENT_NICE:-0}" ./target/release/examples/modbus_load "$clients" "$hz" "$seconds" --addr 127.0.0.1:5021 ${PHASE_LOCKED:+--phase-locked}
echo "daemon resident memory: $(grep VmRSS /proc/$pid/status | awk '{print $2/1024 " MB"}') now, peak $(grep VmHWM /proc/$pid/status | awk '{print $2/1024 " MB"}')"
kill -TERM $pid
wait $pid && echo "daemon stopped cleanly (exit 0)"
