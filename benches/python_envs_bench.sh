#!/usr/bin/env bash
# MiniGrid from Python: headstart_envs beside minigrid 3.2.0 and EnvPool 1.2.5 in one process
# (benches/python_envs_bench.py), pinned to one core. Sets up .venv-bench (EnvPool, minigrid,
# scripts/python/bench-python-envs.txt) and installs a release build of python/ into it.
# Usage: benches/python_envs_bench.sh [python_envs_bench.py arguments, e.g. --task O2Dlh]
set -euo pipefail
cd "$(dirname "$0")/.."
core=${BENCH_CORE:-1}

[ -x .venv/bin/maturin ] || bash scripts/setup.sh
bench_venv=.venv-bench
[ -x "$bench_venv/bin/python" ] || python3 -m venv "$bench_venv"
if ! "$bench_venv/bin/python" -c 'import envpool, minigrid' 2>/dev/null; then
  "$bench_venv/bin/pip" install -q --disable-pip-version-check --no-deps --require-hashes \
    -r scripts/python/bench-python-envs.txt
fi
rm -rf target/wheels/bench
.venv/bin/maturin build --quiet --release --locked -m python/Cargo.toml \
  -i "$bench_venv/bin/python" -o target/wheels/bench >&2
"$bench_venv/bin/pip" install -q --disable-pip-version-check --no-deps --force-reinstall \
  target/wheels/bench/*.whl

taskset -c "$core" "$bench_venv/bin/python" benches/python_envs_bench.py "$@"
