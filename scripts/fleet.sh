#!/usr/bin/env bash
# A line of three cells on one broker: Debian's mosquitto on 127.0.0.1:1884 and three daemons
# on the simulated camera, each its own part (gears of 14, 20 and 30 teeth from `hw-sim gear`,
# each in its own slow scene under out/fleet) and cell id (cell-1..3), publishing under
# line/<cell>/; scripts/line_status.py prints the line's status from the broker every second
# for SECONDS (default 20). Each cell is enrolled once beforehand by `superpose eval --init
# click --state` (the click at the part's most interior pixel of the first frame), so the
# daemons start from their stored references. Usage: scripts/fleet.sh [SECONDS]
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/setup.sh
cargo build --release -q --workspace
dir=out/fleet
mkdir -p "$dir"
teeth=(14 20 30)
for n in 1 2 3; do
    t=${teeth[$((n - 1))]}
    if [ ! -f "$dir/gear$t/scenario.json" ]; then
        ./target/release/hw-sim gear --teeth "$t" --module 1 --width 8 --bore 5 --out "$dir/gear$t.obj"
        ./target/release/hw-sim render --mesh "$dir/gear$t.obj" --scenario slow --frames 90 --seed "$n" --out "$dir/gear$t" 2>/dev/null
    fi
    [ -f "$dir/state-$n/reference.json" ] || ./target/release/superpose eval --dataset "$dir/gear$t" \
        --init click --state "$dir/state-$n" 2>/dev/null
    cat > "$dir/cell-$n.toml" <<TOML
[camera]
source = "sim"
dataset = "gear$t"
scene = 1
realtime = true
loop = true

[object]
mesh = "gear$t.obj"
units = "mm"
symmetry = "auto"

[modbus]
listen = "127.0.0.1:$((5030 + n))"

[web]
listen = "127.0.0.1:$((8090 + n))"

[mqtt]
broker = "127.0.0.1:1884"
topic_prefix = "line"
cell_id = "cell-$n"

[state]
dir = "state-$n"
TOML
done
printf 'listener 1884 127.0.0.1\nallow_anonymous true\npersistence false\n' > "$dir/mosquitto.conf"
/usr/sbin/mosquitto -c "$dir/mosquitto.conf" 2>"$dir/mosquitto.log" &
pids=($!)
trap 'kill "${pids[@]}" 2>/dev/null || true' EXIT
sleep 0.5
for n in 1 2 3; do
    ./target/release/superpose run --config "$dir/cell-$n.toml" 2>"$dir/cell-$n.log" &
    pids+=($!)
done
mosquitto_sub -h 127.0.0.1 -p 1884 -t 'line/#' -v -q 1 -W "${1:-20}" 2>/dev/null \
    | .venv/bin/python scripts/line_status.py
