#!/usr/bin/env bash
# Runs every fuzz target in turn (one at a time: the build machine is shared), each for
# RUNS executions from its corpus, and prints libFuzzer's last status line per target.
# Usage: fuzz/run.sh [RUNS] [TARGET...]   (docs/BENCHMARKS.md, "Fuzzing")
# MAX_TIME=S also stops each target after S seconds (libFuzzer's -max_total_time; 0: none).
set -euo pipefail
cd "$(dirname "$0")"
runs=${1:-1000000}
shift || true
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=(dataset npy shm_frames checkpoint config wal snapshot)
declare -A max_len=([dataset]=4096 [npy]=8192 [shm_frames]=4096 [checkpoint]=16384
    [config]=4096 [wal]=4096 [snapshot]=4096)
export RUSTC_BOOTSTRAP=1 # cargo-fuzz passes nightly-only flags (-Zsanitizer)
cargo fuzz build -O --fuzz-dir .
for target in "${targets[@]}"; do
    mkdir -p "corpus/$target" "artifacts/$target"
    log="artifacts/$target/run.log"
    start=$(date +%s)
    nice -n 5 cargo fuzz run -O --fuzz-dir . "$target" "corpus/$target" -- \
        -runs="$runs" -max_len="${max_len[$target]}" -malloc_limit_mb=1024 \
        -rss_limit_mb=2048 -max_total_time="${MAX_TIME:-0}" -print_final_stats=1 >"$log" 2>&1 || echo "$target: FAILED (see $log)"
    echo "$target: $(( $(date +%s) - start )) s: $(grep -E '^#[0-9]+' "$log" | tail -1)"
    grep -E 'stat::number_of_executed_units|stat::average_exec_per_sec' "$log" || true
done
