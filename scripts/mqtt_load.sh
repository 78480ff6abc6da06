#!/usr/bin/env bash
# MQTT's cost to the pipeline: the demo scene paced by the pipeline (realtime = false), a fresh
# daemon per window, alternating without and with [mqtt] (Debian's mosquitto on 127.0.0.1:1885
# and a mosquitto_sub reading everything, both at nice 19: on a line they run elsewhere), ROUNDS rounds (default 3) of WINDOW seconds (default
# 20) after a 5 s start. Prints the pipeline rate (from /metrics) of each window and the
# medians. Needs the demo scene (scripts/demo.sh). Usage: scripts/mqtt_load.sh [WINDOW] [ROUNDS]
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/setup.sh
cargo build --release -q
[ -f out/demo/slow/scenario.json ] || { echo "run scripts/demo.sh once first (it renders out/demo)" >&2; exit 2; }
window=${1:-20}
rounds=${2:-3}
printf 'listener 1885 127.0.0.1\nallow_anonymous true\npersistence false\n' > out/demo/mqtt-load-mosquitto.conf
nice -n 19 /usr/sbin/mosquitto -c out/demo/mqtt-load-mosquitto.conf 2>/dev/null &
pids=($!)
trap 'kill "${pids[@]}" 2>/dev/null || true' EXIT
sleep 0.5
nice -n 19 mosquitto_sub -h 127.0.0.1 -p 1885 -t 'load/#' -q 1 > /dev/null &
pids+=($!)
frames() { curl -s http://127.0.0.1:8082/metrics | awk '/^superpose_frames_processed_total/ {print $2}'; }
declare -A rates
for r in $(seq "$rounds"); do
    for mode in off on; do
        sed -e 's|"\.\./out/demo/|"|' -e 's/^realtime = true/realtime = false/' \
            -e 's|^listen = "127.0.0.1:8080"|listen = "127.0.0.1:8082"|' config/demo.toml > out/demo/mqtt-load.toml
        [ "$mode" = on ] && printf '\n[mqtt]\nbroker = "127.0.0.1:1885"\ntopic_prefix = "load"\n' >> out/demo/mqtt-load.toml
        ./target/release/superpose run --config out/demo/mqtt-load.toml --listen 127.0.0.1:5023 2>/dev/null &
        pid=$!
        sleep 5
        f0=$(frames); t0=$(date +%s.%N)
        sleep "$window"
        f1=$(frames); t1=$(date +%s.%N)
        kill -TERM $pid; wait $pid || true
        rate=$(echo "($f1 - $f0) / ($t1 - $t0)" | bc -l)
        rates[$mode]+="$rate "
        printf 'round %s: mqtt %-3s pipeline %.1f frames/s\n' "$r" "$mode" "$rate"
    done
done
median() { tr ' ' '\n' | grep . | sort -g | awk '{a[NR]=$1} END {print (NR % 2) ? a[(NR+1)/2] : (a[NR/2] + a[NR/2+1]) / 2}'; }
off=$(echo "${rates[off]}" | median); on=$(echo "${rates[on]}" | median)
printf 'median pipeline rate: mqtt off %.1f, on %.1f frames/s; ratio %.3f\n' "$off" "$on" "$(echo "$on / $off" | bc -l)"
