#!/usr/bin/env bash
# The paper's Procgen Ninja comparison at a frame budget this 2-core machine can finish:
# PPO vs PPO + concurrent IL with Buffer_1ep_random (one random-policy episode per level
# from 25M frames, ranked one-per-level as the run goes), 200 training levels, easy mode,
# the paper's 1 env and 16,384-frame updates, as one resumable sweep:
#   scripts/reproduce-procgen.sh [--seeds 0,1] [--dry-run]
# FRAMES (default 131072: 8 updates) is the budget per run, against the paper's 25M; see
# docs/REPRODUCTION.md, "Procgen". The evaluator is off (actors.eval_episodes=0): the
# paper's Buffer_1ep figures are training returns, and 100 test episodes per version would
# take one of the two cores. Runs go to runs/sweep-procgen; finished ones are archived in
# docs/reproduction/runs, and an unfinished one resumes from its checkpoint.
set -euo pipefail
cd "$(dirname "$0")/.."
bin=${HEADSTART_BIN:-target/release/headstart}
[ -x "$bin" ] || cargo build --release --bin headstart
frames=${FRAMES:-131072}

# Stage 1: the Buffer_1ep_random dataset (deterministic from its arguments; ~200 MB, so
# made here rather than committed).
dataset=data/paper/ninja_buffer1ep_random.safetensors
if [ ! -f "$dataset" ]; then
  "$bin" demos generate --task procgen:ninja --policy random --frames 25000000 \
    --levels 0..200 --envs 64 --seed 0 --keep one-per-level --out "$dataset.partial"
  mv "$dataset.partial" "$dataset"
fi

seeds=0,1
args=()
while [ $# -gt 0 ]; do
  case "$1" in
    --seeds) seeds=$2; shift 2 ;;
    *) args+=("$1"); shift ;;
  esac
done
# One run at a time: each learner uses both cores for its PPO update.
exec "$bin" sweep configs/buffer1ep-random-ninja.toml configs/ppo-ninja.toml \
  "learner.total_frames=$frames" actors.eval_episodes=0 \
  --seeds "$seeds" --out runs/sweep-procgen --archive docs/reproduction/runs --jobs 1 \
  "${args[@]}"
