#!/usr/bin/env bash
# MiniGrid stepping speed on the paper's four tasks, side by side, one JSON line per run:
#   headstart        `headstart env bench --task T --envs 16 --threads 1 --json` (MiniGridVecEnv)
#   envpool          EnvPool 1.2.5, 16 envs, 1 thread (MultiRoom N7S8/N12S10 through kwargs)
#   python-minigrid  Farama minigrid 3.2.0, 1 env
# Uniform-random actions, resets included, every process pinned to the same core (taskset),
# the three interleaved per task so machine noise hits all alike.
# Usage: benches/minigrid_bench.sh [HEADSTART_STEPS (2000000)] [ENVPOOL_STEPS (400000)] [PYTHON_STEPS (20000)]
set -euo pipefail
cd "$(dirname "$0")/.."
headstart_steps=${1:-2000000}
envpool_steps=${2:-400000}
python_steps=${3:-20000}
core=${BENCH_CORE:-1}

[ -x .venv/bin/python ] && .venv/bin/python -c 'import minigrid' 2>/dev/null || bash scripts/setup.sh
bench_venv=.venv-bench
[ -x "$bench_venv/bin/python" ] || python3 -m venv "$bench_venv"
if ! "$bench_venv/bin/python" -c 'import envpool' 2>/dev/null; then
  "$bench_venv/bin/pip" install -q --disable-pip-version-check --no-deps --require-hashes \
    -r scripts/python/bench-minigrid.txt
fi
cargo build --release --bin headstart >&2

for task in O1Dlhb O2Dlh MN7S8 MN12S10; do
  taskset -c "$core" target/release/headstart env bench --task "$task" --envs 16 \
    --steps "$headstart_steps" --threads 1 --json
  taskset -c "$core" "$bench_venv/bin/python" benches/minigrid_python_bench.py envpool "$task" "$envpool_steps"
  taskset -c "$core" .venv/bin/python benches/minigrid_python_bench.py python-minigrid "$task" "$python_steps"
done
