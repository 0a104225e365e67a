#!/usr/bin/env bash
# The paper's MiniGrid experiment matrix, 3 seeds, 10M frames per run, as one resumable
# sweep: `scripts/reproduce-minigrid.sh [--jobs N] [--dry-run]`. Runs go to
# runs/sweep-minigrid (checkpoints, logs); what the figures need of each finished run is
# archived in docs/reproduction/runs, and a run found there is not run again, so on a fresh
# clone this continues where the committed archive stops. Stop it at any time.
# Then: headstart plot --sweep docs/reproduction/runs (figures into docs/reproduction).
set -euo pipefail
cd "$(dirname "$0")/.."
bin=${HEADSTART_BIN:-target/release/headstart}
[ -x "$bin" ] || cargo build --release --bin headstart

# In the order of the paper's claims, so a partial sweep answers the first claims first.
configs=(
  ppo-o1dlhb ppo-mn12s10
  pretrain3k-o1dlhb-90 pretrain3k-o1dlhb-60 pretrain3k-o1dlhb-10
  pretrain3k-mn12s10-90 pretrain3k-mn12s10-60 pretrain3k-mn12s10-10
  pretrain10k-mn12s10-90 pretrain10k-mn12s10-60 pretrain10k-mn12s10-10
  pretrain10k-mn12s10-10-tmax480
  pretrain10k-o1dlhb-90 pretrain10k-o1dlhb-60 pretrain10k-o1dlhb-10
  concurrent-o1dlhb-90 concurrent-o1dlhb-60 concurrent-o1dlhb-10
  concurrent-mn12s10-90 concurrent-mn12s10-60 concurrent-mn12s10-10
  both-o1dlhb-90 both-o1dlhb-60 both-o1dlhb-10
  both-mn12s10-90 both-mn12s10-60 both-mn12s10-10
  lowdata-concurrent-o1dlhb-90-1traj-filled lowdata-concurrent-o1dlhb-90-1traj-almostempty
  lowdata-concurrent-o1dlhb-10-1traj-filled lowdata-concurrent-o1dlhb-10-1traj-almostempty
  lowdata-concurrent-mn12s10-90-2traj-filled lowdata-concurrent-mn12s10-90-2traj-almostempty
  lowdata-concurrent-mn12s10-10-2traj-filled lowdata-concurrent-mn12s10-10-2traj-almostempty
  ppo-mn7s8 ppo-o2dlh
  lowdata-pretrain-o1dlhb-90-1traj lowdata-pretrain-o1dlhb-90-2traj lowdata-pretrain-o1dlhb-90-5traj
  lowdata-pretrain-o1dlhb-90-10traj lowdata-pretrain-o1dlhb-90-20traj
  lowdata-pretrain-mn12s10-90-2traj lowdata-pretrain-mn12s10-90-5traj
  lowdata-pretrain-mn12s10-90-10traj lowdata-pretrain-mn12s10-90-20traj
  lowdata-pretrain-mn12s10-60-5traj
  lowdata-pretrain-mn7s8-90-2traj lowdata-pretrain-mn7s8-90-5traj
  lowdata-pretrain-mn7s8-90-10traj lowdata-pretrain-mn7s8-90-20traj
  lowdata-pretrain-o2dlh-90-2traj lowdata-pretrain-o2dlh-90-5traj
  lowdata-pretrain-o2dlh-90-10traj lowdata-pretrain-o2dlh-90-20traj
  lowdata-pretrain-o1dlhb-10-5traj lowdata-pretrain-o1dlhb-10-20traj
  lowdata-pretrain-mn12s10-10-5traj lowdata-pretrain-mn12s10-10-20traj
  lowdata-pretrain-o1dlhb-90-5traj-doorrow4
)
paths=()
for c in "${configs[@]}"; do paths+=("configs/$c.toml"); done
exec "$bin" sweep "${paths[@]}" --seeds 0,1,2 --out runs/sweep-minigrid \
  --archive docs/reproduction/runs "$@"
