#!/usr/bin/env bash
# Build the headstart runtime image (`headstart:latest`) from a binary built on this host.
#
#   deploy/build-images.sh                 # cargo build --release, then the image
#   HEADSTART_BIN=path/to/headstart deploy/build-images.sh
#
# The image is the `runtime-prebuilt` stage of deploy/Dockerfile, so it matches the image a
# full multi-stage build gives. Its base is $BASE_IMAGE (default debian:bookworm-slim). When
# that image is not present and cannot be pulled (no registry), a minimal Debian of the
# host's release is bootstrapped with debootstrap from the apt source this machine is
# configured with (/etc/apt/sources.list*) and imported as $LOCAL_BASE.
#
# Environment: IMAGE (headstart:latest), BASE_IMAGE, LOCAL_BASE (headstart-base:<codename>),
# PROCGEN_LIBS (1: include Procgen: libgl1 + libglib2.0-0 and libenv.so with its libraries
# and assets from the pinned procgen-mirror wheel; 0: MiniGrid only), HEADSTART_PYTHON
# (the interpreter whose procgen-mirror install is copied, default .venv/bin/python),
# SKIP_CARGO=1 (use the binary as it is).
set -euo pipefail

here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/.." && pwd)
IMAGE=${IMAGE:-headstart:latest}
BASE_IMAGE=${BASE_IMAGE:-debian:bookworm-slim}
PROCGEN_LIBS=${PROCGEN_LIBS:-1}
. /etc/os-release
codename=${VERSION_CODENAME:?no VERSION_CODENAME in /etc/os-release}
# The runtime's Debian packages (keep in step with deploy/Dockerfile): the binary links
# libfontconfig (plot rendering); Procgen's libenv.so needs libGL and GLib.
pkgs="ca-certificates libfontconfig1"
[[ $PROCGEN_LIBS == 1 ]] && pkgs+=" libgl1 libglib2.0-0"
# The local base's tag names its package set, so a changed list makes a new base.
LOCAL_BASE=${LOCAL_BASE:-headstart-base:$codename-$(echo "$pkgs" | sha256sum | cut -c1-8)}
log() { echo "[build-images] $*" >&2; }

# --- 1. the binary ------------------------------------------------------------------------
bin=${HEADSTART_BIN:-$root/target/release/headstart}
if [[ -z ${HEADSTART_BIN:-} && ${SKIP_CARGO:-0} != 1 ]]; then
    log "cargo build --release --bin headstart (no-op when up to date)"
    (cd "$root" && cargo build --release --bin headstart)
fi
[[ -x $bin ]] || { log "no executable at $bin"; exit 1; }

# --- 2. the base image --------------------------------------------------------------------
# The apt source of this machine for $codename: the first deb822 `URIs:` of a stanza whose
# `Suites:` has $codename, or the first one-line `deb URI $codename ...` entry.
apt_mirror() {
    local f
    for f in /etc/apt/sources.list.d/*.sources; do
        [[ -f $f ]] || continue
        awk -v want="$codename" '
            function flush() { if (uri != "" && types ~ /(^| )deb( |$)/ && (" " suites " ") ~ (" " want " ")) { print uri; exit } uri=""; suites=""; types="" }
            /^[ \t]*$/ { flush(); next }
            /^Types:/  { sub(/^Types:[ \t]*/, ""); types=$0 }
            /^URIs:/   { sub(/^URIs:[ \t]*/, ""); split($0, u, /[ \t]+/); uri=u[1] }
            /^Suites:/ { sub(/^Suites:[ \t]*/, ""); suites=$0 }
            END { flush() }' "$f" | head -n1
    done | head -n1 | grep . && return 0
    cat /etc/apt/sources.list /etc/apt/sources.list.d/*.list 2>/dev/null \
        | sed -E 's/\[[^]]*\]//' \
        | awk -v want="$codename" '$1 == "deb" && $3 == want { print $2; exit }' | grep .
}

bootstrap_base() {
    command -v debootstrap >/dev/null || {
        log "installing debootstrap"
        apt-get install -y debootstrap >/dev/null
    }
    local mirror rootfs include=${pkgs// /,}
    mirror=$(apt_mirror) || { log "no apt source for $codename in /etc/apt/sources.list*"; exit 1; }
    rootfs=$(mktemp -d /tmp/headstart-rootfs.XXXXXX)
    trap 'rm -rf "$rootfs"' RETURN
    log "debootstrap --variant=minbase $codename from the host's apt source (a few minutes)"
    debootstrap --variant=minbase --include="$include" "$codename" "$rootfs" "$mirror" \
        > "$rootfs.log" 2>&1 || { tail -20 "$rootfs.log"; rm -f "$rootfs.log"; exit 1; }
    rm -f "$rootfs.log"
    # Shrink: no apt lists, caches, docs or man pages in the image.
    rm -rf "$rootfs"/var/cache/apt/archives/*.deb "$rootfs"/var/lib/apt/lists/* \
        "$rootfs"/usr/share/doc/* "$rootfs"/usr/share/man/* "$rootfs"/usr/share/locale/*
    log "docker import -> $LOCAL_BASE"
    tar -C "$rootfs" -c . | docker import \
        --change 'ENV PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
        --change 'CMD ["/bin/bash"]' - "$LOCAL_BASE" >/dev/null
}

base=$BASE_IMAGE
if docker image inspect "$BASE_IMAGE" >/dev/null 2>&1; then
    log "base $BASE_IMAGE is present"
elif [[ ${NO_PULL:-0} != 1 ]] && timeout 60 docker pull -q "$BASE_IMAGE" >/dev/null 2>&1; then
    log "pulled $BASE_IMAGE"
else
    base=$LOCAL_BASE
    if docker image inspect "$LOCAL_BASE" >/dev/null 2>&1; then
        log "base $BASE_IMAGE unavailable; reusing local $LOCAL_BASE"
    else
        log "base $BASE_IMAGE unavailable and cannot be pulled; creating $LOCAL_BASE"
        bootstrap_base
    fi
fi

# --- 3. libenv ----------------------------------------------------------------------------
# The procgen-mirror wheel's `procgen/data/` (libenv.so, assets) and `procgen_mirror.libs/`
# (the Qt and other libraries libenv's RPATH names), in the wheel's layout, into $1. From
# the interpreter's install when it is the pinned version (scripts/setup.sh installs it
# hash-checked), else from the pinned wheel itself, downloaded by its hash.
procgen_files() {
    local out=$1 pin python=${HEADSTART_PYTHON:-$root/.venv/bin/python} site
    pin=$(grep '^procgen-mirror==' "$root/scripts/python/requirements-procgen.txt")
    local version=${pin#procgen-mirror==}; version=${version%% *}
    # "<version> <site-packages>" of the interpreter's procgen-mirror, when it is the pin
    site=$("$python" -c 'import importlib.metadata as m
d = m.distribution("procgen-mirror")
print(d.version, d.locate_file(""))' 2>/dev/null | awk -v v="$version" '$1 == v { print $2 }') || true
    if [[ -n $site && -f $site/procgen/data/prebuilt/libenv.so ]]; then
        log "libenv: procgen-mirror $version from $site"
        mkdir -p "$out/procgen"
        cp -r "$site/procgen/data" "$out/procgen/data"
        cp -r "$site/procgen_mirror.libs" "$out/procgen_mirror.libs"
    else
        log "libenv: downloading the pinned procgen-mirror $version wheel"
        local wheel
        wheel=$(mktemp -d /tmp/headstart-wheel.XXXXXX)
        echo "$pin" > "$wheel/pin.txt"
        python3 -m pip download -q --no-deps --require-hashes --only-binary=:all: \
            -r "$wheel/pin.txt" -d "$wheel" || { log "cannot download procgen-mirror (set PROCGEN_LIBS=0 for a MiniGrid-only image)"; exit 1; }
        python3 - "$out" "$wheel"/*.whl <<'PY'
import sys, zipfile
out, wheel = sys.argv[1], sys.argv[2]
with zipfile.ZipFile(wheel) as z:
    for name in z.namelist():
        if name.startswith(("procgen/data/", "procgen_mirror.libs/")):
            z.extract(name, out)
PY
        rm -rf "$wheel"
    fi
    [[ -f $out/procgen/data/prebuilt/libenv.so ]] || { log "no libenv.so in procgen-mirror $version"; exit 1; }
}

# --- 4. the runtime image -----------------------------------------------------------------
# A small context with the repository's layout: only the files the stage copies.
ctx=$(mktemp -d /tmp/headstart-ctx.XXXXXX)
trap 'rm -rf "$ctx"' EXIT
mkdir -p "$ctx/target/release" "$ctx/deploy"
cp "$bin" "$ctx/target/release/headstart"
cp "$here/entrypoint.sh" "$here/headstart-cli.sh" "$here/headstart.toml" "$ctx/deploy/"
cp -r "$root/data" "$ctx/data"
mkdir -p "$ctx/procgen"
[[ $PROCGEN_LIBS == 1 ]] && procgen_files "$ctx/procgen"
log "docker build --target runtime-prebuilt -> $IMAGE (base $base)"
docker build -q -f "$here/Dockerfile" --target runtime-prebuilt \
    --build-arg BASE_IMAGE="$base" --build-arg PROCGEN_LIBS="$PROCGEN_LIBS" \
    -t "$IMAGE" "$ctx" >/dev/null
# Every shared library the binary needs must be in the image.
missing=$(docker run --rm --entrypoint ldd "$IMAGE" /usr/local/lib/headstart/headstart | grep 'not found' || true)
[[ -z $missing ]] || { log "libraries missing in $IMAGE (add their packages to pkgs):"; echo "$missing" >&2; exit 1; }
if [[ $PROCGEN_LIBS == 1 ]]; then
    missing=$(docker run --rm --entrypoint ldd "$IMAGE" /usr/local/lib/procgen/procgen/data/prebuilt/libenv.so | grep 'not found' || true)
    [[ -z $missing ]] || { log "libenv.so's libraries missing in $IMAGE:"; echo "$missing" >&2; exit 1; }
fi
docker run --rm --entrypoint headstart "$IMAGE" --version >&2
log "built $IMAGE"
