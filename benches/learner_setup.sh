#!/usr/bin/env bash
# Creates .venv-bench with PyTorch for benches/learner_torch.py (see scripts/python/bench-learner.txt).
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
python3 -m venv "$root/.venv-bench"
"$root/.venv-bench/bin/pip" install -q -r "$root/scripts/python/bench-learner.txt"
"$root/.venv-bench/bin/python" -c 'import torch; print("torch", torch.__version__)'
