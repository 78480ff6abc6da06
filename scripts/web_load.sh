#!/usr/bin/env bash
# The web page's cost to the pipeline: `superpose run` on the demo scene paced by the pipeline
# (realtime = false: the rate is what the pipeline can do; REALTIME=1: the camera at 30 fps as
# in the demo, the cost then shows as dropped frames), the page on 127.0.0.1:8081, and
# scripts/web_viewers.py alternating 0 and VIEWERS viewers (default 4) in windows of WINDOW
# seconds (default 20) for ROUNDS rounds (default 3). The viewers are browsers on other
# machines in production; here they share the 2 cores, at nice CLIENT_NICE (default 19).
# Needs the demo scene (scripts/demo.sh). Usage: scripts/web_load.sh [VIEWERS] [WINDOW] [ROUNDS]
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/setup.sh
cargo build --release -q
[ -f out/demo/slow/scenario.json ] || { echo "run scripts/demo.sh once first (it renders out/demo)" >&2; exit 2; }
realtime=false
[ "${REALTIME:-0}" = 1 ] && realtime=true
sed -e 's|"\.\./out/demo/|"|' -e "s/^realtime = true/realtime = $realtime/" \
    -e 's|^listen = "127.0.0.1:8080"|listen = "127.0.0.1:8081"|' \
    config/demo.toml > out/demo/web-load.toml
./target/release/superpose run --config out/demo/web-load.toml --listen 127.0.0.1:5022 2>out/demo/web-load-daemon.log &
pid=$!
trap 'kill $pid 2>/dev/null || true' EXIT
for _ in $(seq 100); do curl -sf http://127.0.0.1:8081/healthz >/dev/null 2>&1 && break; sleep 0.2; done
nice -n "${CLIENT_NICE:-19}" .venv/bin/python scripts/web_viewers.py --url http://127.0.0.1:8081 --viewers "${1:-4}" --window "${2:-20}" --rounds "${3:-3}"
kill -TERM $pid
wait $pid && echo "daemon stopped cleanly (exit 0)"
