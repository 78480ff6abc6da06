#!/usr/bin/env bash
# The cost of a line's interfaces to the pipeline: the demo scene paced by the pipeline
# (realtime = false), a fresh daemon per window, alternating without and with WHAT: mqtt
# ([mqtt] to Debian's mosquitto on 127.0.0.1:1886, a mosquitto_sub reading everything), opcua
# ([opcua] with a client, scripts/opcua_watch.py, subscribed to every result variable at 100 ms
# and reading the result JSON ten times a second) or both (the default); broker and clients at
# nice 19 (on a line they run elsewhere). ROUNDS rounds (default 3) of WINDOW seconds (default
# 20) after a 5 s start. Prints the pipeline rate (from /metrics) of each window and the
# medians. Needs the demo scene (scripts/demo.sh).
# Usage: scripts/cells_load.sh [WINDOW] [ROUNDS] [mqtt|opcua|both]
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/setup.sh
cargo build --release -q
[ -f out/demo/slow/scenario.json ] || { echo "run scripts/demo.sh once first (it renders out/demo)" >&2; exit 2; }
window=${1:-20}
rounds=${2:-3}
what=${3:-both}
case "$what" in mqtt | opcua | both) ;; *) echo "WHAT is mqtt, opcua or both, not $what" >&2; exit 2 ;; esac
printf 'listener 1886 127.0.0.1\nallow_anonymous true\npersistence false\n' > out/demo/cells-load-mosquitto.conf
nice -n 19 /usr/sbin/mosquitto -c out/demo/cells-load-mosquitto.conf 2>/dev/null &
pids=($!)
trap 'kill "${pids[@]}" 2>/dev/null || true' EXIT
sleep 0.5
nice -n 19 mosquitto_sub -h 127.0.0.1 -p 1886 -t 'load/#' -q 1 > /dev/null &
pids+=($!)
frames() { curl -s http://127.0.0.1:8083/metrics | awk '/^superpose_frames_processed_total/ {print $2}'; }
declare -A rates
for r in $(seq "$rounds"); do
    for mode in off on; do
        sed -e 's|"\.\./out/demo/|"|' -e 's/^realtime = true/realtime = false/' \
            -e 's|^listen = "127.0.0.1:8080"|listen = "127.0.0.1:8083"|' config/demo.toml > out/demo/cells-load.toml
        if [ "$mode" = on ] && [ "$what" != opcua ]; then
            printf '\n[mqtt]\nbroker = "127.0.0.1:1886"\ntopic_prefix = "load"\n' >> out/demo/cells-load.toml
        fi
        if [ "$mode" = on ] && [ "$what" != mqtt ]; then
            printf '\n[opcua]\nlisten = "127.0.0.1:4846"\nallow_none = true\npki_dir = "state/cells-load-pki"\n' >> out/demo/cells-load.toml
        fi
        ./target/release/superpose run --config out/demo/cells-load.toml --listen 127.0.0.1:5024 2>/dev/null &
        pid=$!
        sleep 5
        watch=""
        if [ "$mode" = on ] && [ "$what" != mqtt ]; then
            nice -n 19 .venv/bin/python scripts/opcua_watch.py opc.tcp://127.0.0.1:4846/ &
            watch=$!
            sleep 2
        fi
        f0=$(frames); t0=$(date +%s.%N)
        sleep "$window"
        f1=$(frames); t1=$(date +%s.%N)
        [ -n "$watch" ] && { kill -TERM "$watch"; wait "$watch" || true; }
        kill -TERM $pid; wait $pid || true
        rate=$(echo "($f1 - $f0) / ($t1 - $t0)" | bc -l)
        rates[$mode]+="$rate "
        printf 'round %s: %s %-3s pipeline %.1f frames/s\n' "$r" "$what" "$mode" "$rate"
    done
done
median() { tr ' ' '\n' | grep . | sort -g | awk '{a[NR]=$1} END {print (NR % 2) ? a[(NR+1)/2] : (a[NR/2] + a[NR/2+1]) / 2}'; }
off=$(echo "${rates[off]}" | median); on=$(echo "${rates[on]}" | median)
printf 'median pipeline rate: %s off %.1f, on %.1f frames/s; ratio %.3f\n' "$what" "$off" "$on" "$(echo "$on / $off" | bc -l)"
