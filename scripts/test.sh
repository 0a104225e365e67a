#!/usr/bin/env bash
# The test command: sets up what the tests need (idempotent), builds the test profile
# once, and runs every test of the workspace, the Python conformance peers included.
set -euo pipefail
cd "$(dirname "$0")/.."

scripts/setup.sh
export HEADSTART_PYTHON="$PWD/.venv/bin/python"

cargo fmt --all -- --check
python3 scripts/check-refs.py --self-test; python3 scripts/check-refs.py
cargo build --workspace --all-targets --locked

# The `cuda` feature compiles here without a GPU (scripts/setup-cuda.sh: CUDA 13.0 from
# pinned PyPI wheels, a link-time driver stub), but a cold check costs ~31 min on the 2-core
# machine, ~15 of them nvcc building candle's kernels, which nothing else shares: over the
# test command's time budget, so it runs only when asked (docs/BENCHMARKS.md, "CUDA build").
if [ "${HEADSTART_CUDA_CHECK:-0}" = 1 ]; then
  scripts/setup-cuda.sh
  (. .venv-cuda/cuda-env.sh && cargo check --workspace --locked --features cuda)
fi

# The Kubernetes manifests (deploy/k8s), rendered and schema-checked; no cluster needed.
HEADSTART_BIN="${CARGO_TARGET_DIR:-$PWD/target}/debug/headstart" scripts/k8s-validate.sh

# The docker compose deployment, from the test build's binary, whenever an engine runs:
# both transports, gRPC between containers, then the shared-memory uplink. Measured on the
# 2-core machine: compose part 55 s (grpc) and 71 s (shm), plus one image build (~3 min when
# the binary changed, seconds when cached).
if docker info >/dev/null 2>&1; then
  for transport in grpc shm; do
    TRANSPORT=$transport HEADSTART_BIN="${CARGO_TARGET_DIR:-$PWD/target}/debug/headstart" \
      scripts/compose-test.sh
  done
  # Procgen Ninja actors in containers (libenv.so from the image), the IMPALA learner.
  TASK=procgen HEADSTART_BIN="${CARGO_TARGET_DIR:-$PWD/target}/debug/headstart" \
    scripts/compose-test.sh
  # The Swarm stack (docker-compose.yml + docker-stack.yml) on a one-node swarm: scaled to
  # 3 then 6 actors, an actor task killed, the buffer-server service restarted. Measured on
  # the 2-core machine: swarm part 47-49 s, whole script 60-65 s with the image cached (its own
  # tag, headstart:swarm-test; ~6.5 min the first time, when the base is bootstrapped).
  HEADSTART_BIN="${CARGO_TARGET_DIR:-$PWD/target}/debug/headstart" scripts/swarm-test.sh
  # Actors on other "hosts" (private Docker networks, one behind the delay proxy): a sync
  # run's weights equal a single-host `headstart train`'s, then a cut link, a paused buffer
  # server and a killed actor container, with nothing acknowledged lost. Measured on the
  # 2-core machine at load average ~20 with a release binary in the image: 81-103 s, plus
  # ~25 s for the image build (its own tag, headstart:multihost-test; the base is shared
  # with the compose test). The debug binary's roles are slower: expect more.
  HEADSTART_BIN="${CARGO_TARGET_DIR:-$PWD/target}/debug/headstart" scripts/multihost-test.sh
else
  echo "compose, swarm and multihost tests skipped: no Docker engine answers 'docker info' on this machine"
fi

cargo nextest run --workspace --all-targets --locked --no-fail-fast
