#!/usr/bin/env bash
# The main job, for now: the simulator and the pipeline end to end. It makes a 20-tooth gear,
# renders a slow-motion scene of it as a BOP dataset under out/demo, and runs the pipeline over
# it as if live from one click (`superpose eval --init click`), printing the accuracy.
# (When the daemon lands, this becomes `superpose run --config config/demo.toml`.)
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/setup.sh

cargo build --release --workspace
out=out/demo
mkdir -p "$out"
./target/release/hw-sim gear --teeth 20 --module 1 --width 8 --bore 5 --out "$out/gear20.obj"
./target/release/superpose mesh-info "$out/gear20.obj"
./target/release/hw-sim render --mesh "$out/gear20.obj" --scenario slow --frames 90 --seed 1 --out "$out/slow"
./target/release/superpose scene-info "$out/slow/test/000001"
./target/release/superpose eval --dataset "$out/slow" --init click --report "$out/report.json" --results "$out/results.csv"
echo "demo: BOP scene in $out/slow, BOP19 results in $out/results.csv, report in $out/report.json"
