#!/usr/bin/env bash
# Coverage-guided fuzzing (cargo-fuzz, libFuzzer, the nightly toolchain) of every parser that
# takes outside input: config, meshes (PLY, OBJ, STL), PNG images, BOP JSON and results, the
# stored reference, V4L2 buffers, Modbus frames. Not part of the test command (which runs the
# bounded randomised pass over the same entry points, tests/fuzz.rs).
# Usage: scripts/fuzz.sh [SECONDS per target, default 600] [JOBS in parallel, default 1] [TARGET...]
# Seeds come from the test suite's seeds; findings land in fuzz/artifacts/<target>/, and the
# summary (runs, coverage, findings per target) in fuzz/summary.txt.
set -euo pipefail
cd "$(dirname "$0")/.."
seconds=${1:-600}
jobs=${2:-1}
shift $(( $# > 2 ? 2 : $# ))
command -v cargo-fuzz >/dev/null || cargo install cargo-fuzz --locked
rustup toolchain list | grep -q nightly || { echo "fuzz: needs the nightly toolchain (rustup toolchain list)" >&2; exit 2; }
source scripts/setup.sh
SUPERPOSE_FUZZ_CORPUS="$PWD/fuzz/corpus" SUPERPOSE_FUZZ_ITERS=0 cargo test --release -q --test fuzz >/dev/null
targets=("$@")
[ ${#targets[@]} -gt 0 ] || mapfile -t targets < <(cargo +nightly fuzz list --fuzz-dir fuzz)
# Release code with debug assertions on (-a): an overflow is a finding, not a silent wrap.
cargo +nightly fuzz build --fuzz-dir fuzz -O -a
: > fuzz/summary.txt
run() {
    local t=$1 log=fuzz/$1.log
    mkdir -p "fuzz/corpus/$t" "fuzz/artifacts/$t"
    cargo +nightly fuzz run --fuzz-dir fuzz -O -a "$t" "fuzz/corpus/$t" -- \
        -max_total_time="$seconds" -timeout=10 -rss_limit_mb=4096 -print_final_stats=1 \
        -artifact_prefix="fuzz/artifacts/$t/" >"$log" 2>&1 || true
    local runs secs cov findings
    runs=$(grep -o 'Done [0-9]* runs' "$log" | grep -o '[0-9]*' || true)
    secs=$(grep -o 'runs in [0-9]* second' "$log" | grep -o '[0-9]*' || true)
    cov=$(grep -o 'cov: [0-9]*' "$log" | tail -1 | grep -o '[0-9]*' || echo "?")
    # A finding: a crash file, or the fuzzer stopped by a panic or a deadly signal.
    findings=$(find "fuzz/artifacts/$t" -type f | wc -l)
    if grep -q -e 'panicked at' -e 'ERROR: libFuzzer' "$log"; then
        findings=$((findings > 0 ? findings : 1))
        runs=$(grep -o '^#[0-9]*' "$log" | tail -1 | tr -d '#')
        secs="stopped early"
        grep -m1 -A1 'panicked at' "$log" | tail -2 | sed "s/^/$t: /" | tee -a fuzz/summary.txt
    fi
    echo "$t: ${secs:-?} s, ${runs:-?} runs, coverage $cov edges, $findings findings" | tee -a fuzz/summary.txt
}
i=0
for t in "${targets[@]}"; do
    run "$t" &
    i=$((i + 1))
    if (( i % jobs == 0 )); then wait; fi
done
wait
