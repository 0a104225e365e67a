#!/usr/bin/env bash
# Creates .venv-bench with PyTorch for benches/learner_torch.py and benches/train_torch.py
# (scripts/python/bench-learner.txt), plus Python Procgen for benches/train_torch_procgen.py:
# the same procgen-mirror set as the project .venv (scripts/python/requirements-procgen.txt),
# installed with the flags that file asks for on its "# pip-flags:" line (--no-deps: its
# packages declare numpy<2, while the numpy 2.4.6 pinned for torch works for all they use).
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
venv="$root/.venv-bench"
python3 -m venv "$venv"
"$venv/bin/pip" install -q --disable-pip-version-check -r "$root/scripts/python/bench-learner.txt"
req="$root/scripts/python/requirements-procgen.txt"
flags=$(sed -n 's/^# pip-flags: *//p' "$req")
# shellcheck disable=SC2086  # the flags are words on purpose
"$venv/bin/pip" install -q --disable-pip-version-check $flags -r "$req"
"$venv/bin/python" -c 'import torch; print("torch", torch.__version__)'
"$venv/bin/python" -W ignore -c 'import procgen, procgen.env; print("procgen", procgen.__file__)'
