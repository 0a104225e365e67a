#!/usr/bin/env bash
# Idempotent setup for building and testing headstart on a fresh Debian machine:
# system libraries (Procgen's libenv.so needs libGL and glib), cargo-nextest, and the
# project's Python venv (.venv) with the pinned reference packages in scripts/python/, and the
# headstart_envs package (python/) built into it.
set -euo pipefail
cd "$(dirname "$0")/.."

need_pkgs=()
for pkg in libgl1 libglib2.0-0 python3-venv; do
  dpkg -s "$pkg" >/dev/null 2>&1 || need_pkgs+=("$pkg")
done
# python3-venv is only needed when the interpreter has no venv module
if python3 -c 'import venv, ensurepip' >/dev/null 2>&1; then
  need_pkgs=("${need_pkgs[@]/python3-venv}")
fi
need_pkgs=($(printf '%s\n' "${need_pkgs[@]}" | grep -v '^$' || true))
if [ ${#need_pkgs[@]} -gt 0 ]; then
  echo "setup: installing system packages: ${need_pkgs[*]}"
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${need_pkgs[@]}" >/dev/null
fi

command -v cargo-nextest >/dev/null 2>&1 || cargo install --locked cargo-nextest

VENV=.venv
[ -x "$VENV/bin/python" ] || python3 -m venv "$VENV"
stamp="$VENV/.requirements.sha256"
want=$(cat scripts/python/requirements-*.txt | sha256sum | cut -d' ' -f1)
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  echo "setup: installing Python requirements into $VENV"
  "$VENV/bin/pip" install -q --disable-pip-version-check --upgrade pip
  for req in scripts/python/requirements-*.txt; do
    # a file may ask for extra pip flags on a "# pip-flags:" line (procgen's: --no-deps)
    flags=$(sed -n 's/^# pip-flags: *//p' "$req")
    "$VENV/bin/pip" install -q --disable-pip-version-check $flags -r "$req"
  done
  echo "$want" > "$stamp"
fi
# The headstart_envs Python package (python/, PyO3 + maturin, a release build in target/):
# rebuilt only when a file it is built from changed (or it does not import).
pkg_stamp="$VENV/.headstart_envs.sha256"
pkg_want=$( (find python envs -type f \( -name '*.rs' -o -name '*.py' -o -name '*.toml' \) \
    -not -path 'python/tests/*' -not -path 'envs/tests/*' -print0 | LC_ALL=C sort -z | xargs -0 sha256sum
  sha256sum Cargo.toml Cargo.lock) | sha256sum | cut -d' ' -f1)
if [ "$(cat "$pkg_stamp" 2>/dev/null)" != "$pkg_want" ] || ! "$VENV/bin/python" -c 'import headstart_envs' 2>/dev/null; then
  echo "setup: building headstart_envs (python/) into $VENV"
  # (maturin's build backend runs the maturin executable it finds on PATH)
  PATH="$PWD/$VENV/bin:$PATH" MATURIN_PEP517_ARGS="--locked" "$VENV/bin/pip" install -q --disable-pip-version-check \
    --no-build-isolation --no-deps --force-reinstall ./python
  echo "$pkg_want" > "$pkg_stamp"
fi
echo "setup: ok"
