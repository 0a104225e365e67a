#!/usr/bin/env bash
# Procgen stepping speed, side by side, one JSON line per run:
#   c-libenv   benches/procgen_c_harness.c: libenv.so driven from C, no wrapper (the floor)
#   headstart  `headstart env bench --task procgen:<game>` (ProcgenVecEnv, all bookkeeping)
#   gym3       procgen's own ProcgenGym3Env in Python
#   envpool    EnvPool 1.2.5's Procgen in Python
# All: 16 envs, one thread, easy, 200 levels, uniform-random actions, creation not timed.
# The four are interleaved and repeated (REPEATS, default 3) so machine noise hits all alike.
# Usage: benches/procgen_bench.sh [STEPS_PER_RUN (default 200000)] [GAMES (default "ninja climber")]
set -euo pipefail
cd "$(dirname "$0")/.."
steps=${1:-200000}
games=${2:-ninja climber}
repeats=${REPEATS:-3}

# EnvPool's Procgen links the system Qt5 (libenv.so brings its own bundled copy).
if ! dpkg -s libqt5gui5 >/dev/null 2>&1; then
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends libqt5gui5 >/dev/null
fi
[ -x .venv/bin/python ] && .venv/bin/python -c 'import procgen' 2>/dev/null || bash scripts/setup.sh
bench_venv=.venv-bench
[ -x "$bench_venv/bin/python" ] || python3 -m venv "$bench_venv"
stamp="$bench_venv/.bench-procgen.sha256"
want=$(sha256sum scripts/python/bench-procgen.txt | cut -d' ' -f1)
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  "$bench_venv/bin/pip" install -q --disable-pip-version-check --no-deps --require-hashes \
    -r scripts/python/bench-procgen.txt
  echo "$want" > "$stamp"
fi

cargo build -q --release --bin headstart
harness=target/release/procgen_c_harness
gcc -O2 -Wall -o "$harness" benches/procgen_c_harness.c -ldl
pkg=$(.venv/bin/python -c "import importlib.util, os; print(os.path.dirname(importlib.util.find_spec('procgen').origin))")

for game in $games; do
  for _ in $(seq "$repeats"); do
    "$harness" "$pkg/data/prebuilt/libenv.so" "$pkg/data/assets/" "$game" 16 "$steps" 200
    target/release/headstart env bench --task "procgen:$game" --envs 16 --threads 1 \
      --steps "$steps" --num-levels 200 --json
    .venv/bin/python benches/procgen_python_bench.py --impl gym3 --game "$game" --envs 16 \
      --steps "$steps" --num-levels 200 2>/dev/null
    "$bench_venv/bin/python" benches/procgen_python_bench.py --impl envpool --game "$game" \
      --envs 16 --steps "$steps" --num-levels 200 2>/dev/null
  done
done
