#!/usr/bin/env bash
# The GPU check, for a machine with one NVIDIA GPU (a few minutes once the build is done):
#   1. finds the GPU (nvidia-smi) and compiles candle's kernels for its compute capability;
#   2. builds `headstart --features cuda` (release) with the CUDA toolkit on PATH, else with
#      the one scripts/setup-cuda.sh lays out from PyPI wheels; or takes a built one (--bin);
#   3. `headstart bench learner` on the GPU (PPO update, BC step, IMPALA forward+backward at
#      batch 256) and, for comparison on the same host, on the CPU;
#   4. a short PPO run on Procgen Ninja on the GPU (`train --serial`, 64 envs, 3 updates of
#      16,384 frames: the ppo-ninja config's update size);
# and prints one JSON object with the figures on stdout (logs go to stderr).
#
#   scripts/gpu-check.sh [--bin PATH] [--out DIR]
#     --bin PATH  a `--features cuda` headstart built elsewhere (a GPU host without cargo)
#     --out DIR   keep the logs, bench outputs and run folder there (default: a temp dir)
#   GPU_CHECK_FRAMES (49152) frames of the Ninja run; CUDA_COMPUTE_CAP overrides the GPU's.
# Exits 2 with a message naming what is missing when there is no GPU, driver or toolkit.
set -euo pipefail
cd "$(dirname "$0")/.."

elapsed() { awk -v a="$1" -v b="$(date +%s.%N)" 'BEGIN { printf "%.1f", b - a }'; }
fail() {
  echo "gpu-check: $*" >&2
  exit 2
}

bin=""
out=""
while [ $# -gt 0 ]; do
  case "$1" in
    --bin) bin="${2:?--bin needs a path}"; shift 2 ;;
    --out) out="${2:?--out needs a folder}"; shift 2 ;;
    *) fail "unknown argument $1 (usage: scripts/gpu-check.sh [--bin PATH] [--out DIR])" ;;
  esac
done
if [ -z "$out" ]; then
  out=$(mktemp -d -t headstart-gpu-check.XXXXXX)
fi
mkdir -p "$out"
frames="${GPU_CHECK_FRAMES:-49152}"

# 1. The GPU. Without nvidia-smi there is no NVIDIA driver, so no GPU to check.
command -v nvidia-smi >/dev/null 2>&1 ||
  fail "no NVIDIA driver on this machine (nvidia-smi not found): the GPU check needs a host with an NVIDIA GPU"
gpu_csv=$(nvidia-smi --query-gpu=name,compute_cap,driver_version,memory.total \
  --format=csv,noheader,nounits 2>&1) || fail "nvidia-smi finds no usable GPU: $gpu_csv"
gpu_line=$(printf '%s\n' "$gpu_csv" | head -n 1)
[ -n "$gpu_line" ] || fail "nvidia-smi lists no GPU"
gpu_cap=$(printf '%s' "$gpu_line" | cut -d, -f2 | tr -d ' .')
case "$gpu_cap" in
  '' | *[!0-9]*) fail "cannot read the compute capability from nvidia-smi's line: $gpu_line" ;;
esac
export CUDA_COMPUTE_CAP="${CUDA_COMPUTE_CAP:-$gpu_cap}"
echo "gpu-check: GPU $gpu_line; kernels for compute capability $CUDA_COMPUTE_CAP" >&2

# 2. The toolkit (to build, and its libraries at run time) and the binary.
if command -v nvcc >/dev/null 2>&1; then
  toolkit_root=$(dirname "$(dirname "$(command -v nvcc)")")
  toolkit=system
else
  scripts/setup-cuda.sh >&2
  # shellcheck source=/dev/null
  . .venv-cuda/cuda-env.sh
  toolkit_root="$CUDA_ROOT"
  toolkit=wheels
fi
nvcc_release=$(nvcc --version | sed -n 's/.*release \([0-9.]*\),.*/\1/p')
toolkit="$toolkit nvcc $nvcc_release ($toolkit_root)"
build_s=""
if [ -z "$bin" ]; then
  command -v cargo >/dev/null 2>&1 ||
    fail "no cargo here to build with: build on a machine with one (scripts/setup-cuda.sh, then cargo build --release --locked --features cuda --bin headstart) and pass --bin"
  echo "gpu-check: cargo build --release --locked --features cuda --bin headstart" >&2
  start=$(date +%s.%N)
  cargo build --release --locked --features cuda --bin headstart >"$out/build.log" 2>&1 ||
    fail "the cuda build failed; the end of $out/build.log:
$(tail -n 30 "$out/build.log")"
  build_s=$(elapsed "$start")
  bin=target/release/headstart
fi
[ -x "$bin" ] || fail "$bin is not an executable"

# The binary links the toolkit's libraries (libcudart, libcublas, libcurand, libnvrtc) and the
# driver's libcuda.so.1: look for what the loader cannot find in the toolkit, then in the
# CUDA wheels of this host's Python (a PyTorch install carries them).
missing_libs() { ldd "$bin" | awk '/not found/ {print $1}'; }
if [ -n "$(missing_libs)" ]; then
  for dir in "$toolkit_root/lib64" "$toolkit_root/lib" \
    "$(python3 -c 'import nvidia, os; print(os.path.join(list(nvidia.__path__)[0], "cu13", "lib"))' 2>/dev/null || true)"; do
    [ -d "$dir" ] && export LD_LIBRARY_PATH="$dir${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
  done
fi
still=$(missing_libs | tr '\n' ' ')
[ -z "$still" ] || fail "$bin needs libraries the loader cannot find: $still(libcuda.so.1 comes with the NVIDIA driver; the others with the CUDA toolkit)"

# 3. The learner bench: the GPU, then the CPU on the same host.
bench_args=(bench learner --ppo-iters 5 --bc-iters 50 --impala-batch 256)
echo "gpu-check: headstart ${bench_args[*]} --device cuda --impala-iters 20" >&2
timeout 300 "$bin" "${bench_args[@]}" --device cuda --impala-iters 20 >"$out/bench-gpu.json" 2>"$out/bench-gpu.log" ||
  fail "the GPU learner bench failed; the end of $out/bench-gpu.log:
$(tail -n 20 "$out/bench-gpu.log")"
echo "gpu-check: headstart ${bench_args[*]} --device cpu --impala-iters 3" >&2
timeout 300 "$bin" "${bench_args[@]}" --device cpu --impala-iters 3 >"$out/bench-cpu.json" 2>"$out/bench-cpu.log" ||
  fail "the CPU learner bench failed; the end of $out/bench-cpu.log:
$(tail -n 20 "$out/bench-cpu.log")"

# 4. Procgen Ninja PPO on the GPU. libenv.so comes from HEADSTART_PROCGEN_LIB, else the procgen
# package of HEADSTART_PYTHON or .venv (scripts/setup.sh installs it).
if [ -z "${HEADSTART_PROCGEN_LIB:-}" ]; then
  python="${HEADSTART_PYTHON:-.venv/bin/python}"
  "$python" -c 'import importlib.util, sys; sys.exit(importlib.util.find_spec("procgen") is None)' 2>/dev/null ||
    fail "procgen's libenv.so not found: run scripts/setup.sh, or set HEADSTART_PROCGEN_LIB (.../procgen/data/prebuilt/libenv.so) or HEADSTART_PYTHON"
fi
train_args=(train --serial --task procgen:ninja --num-train-levels 200 --envs 64
  --steps-per-update 16384 --max-frames "$frames" --checkpoint-every 0 --seed 0
  --run-dir "$out/ninja")
rm -rf "$out/ninja"
echo "gpu-check: headstart ${train_args[*]}" >&2
start=$(date +%s.%N)
timeout 600 "$bin" "${train_args[@]}" >"$out/train.log" 2>&1 ||
  fail "the Ninja run failed; the end of $out/train.log:
$(tail -n 20 "$out/train.log")"
train_s=$(elapsed "$start")

python3 scripts/python/gpu_check_summary.py --gpu "$gpu_line" --toolkit "$toolkit" \
  --compute-cap "$CUDA_COMPUTE_CAP" ${build_s:+--build-s "$build_s"} \
  --bench-gpu "$out/bench-gpu.json" --bench-cpu "$out/bench-cpu.json" \
  --metrics "$out/ninja/metrics.jsonl" --train-s "$train_s" --train-command "headstart ${train_args[*]}"
echo "gpu-check: ok (logs in $out)" >&2
