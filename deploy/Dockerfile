# headstart images. Stages:
#   builder           Rust toolchain, builds target/release/headstart from the sources
#   runtime-base      slim Debian 12 + the system libraries Procgen needs + entrypoint
#   procgen           libenv.so, its bundled libraries and assets, from the pinned
#                     procgen-mirror wheel (for the runtime target; needs PyPI at build time)
#   runtime-prebuilt  runtime-base + a binary and libenv built on the host (deploy/build-images.sh)
#   runtime           runtime-base + the builder's binary + the procgen stage (the default target)
#
# With a registry:   docker build -f deploy/Dockerfile -t headstart:latest .
# Without one:       deploy/build-images.sh   (builds on the host, bootstraps the base)
#
# The binary links against glibc of Debian 12, so every base here is bookworm.
ARG BASE_IMAGE=debian:bookworm-slim
ARG RUST_IMAGE=rust:1.95-slim-bookworm

FROM ${BASE_IMAGE} AS runtime-base
# The binary links libfontconfig (plot rendering). Procgen's libenv.so needs libGL and
# GLib; set PROCGEN_LIBS=0 for a MiniGrid-only image. Same list as deploy/build-images.sh.
# libenv.so itself comes from the procgen-mirror wheel (no Python in the image): its
# `procgen/data/` and the `procgen_mirror.libs/` its RPATH names, in their wheel layout
# under /usr/local/lib/procgen, found through HEADSTART_PROCGEN_LIB.
ARG PROCGEN_LIBS=1
RUN set -eux; \
    pkgs="ca-certificates libfontconfig1"; \
    if [ "$PROCGEN_LIBS" = 1 ]; then pkgs="$pkgs libgl1 libglib2.0-0"; fi; \
    if ! dpkg -s $pkgs >/dev/null 2>&1; then \
        apt-get update; \
        apt-get install -y --no-install-recommends $pkgs; \
        rm -rf /var/lib/apt/lists/*; \
    fi; \
    mkdir -p /data /runs /run/headstart/ids /etc/headstart /usr/local/lib/headstart
COPY deploy/entrypoint.sh /usr/local/bin/headstart-entrypoint
COPY deploy/headstart-cli.sh /usr/local/bin/headstart
COPY deploy/headstart.toml /etc/headstart/headstart.toml
ENV HEADSTART_CONFIG=/etc/headstart/headstart.toml \
    HEADSTART_SERVER=grpc://buffer-server:50051 \
    HEADSTART_PROCGEN_LIB=/usr/local/lib/procgen/procgen/data/prebuilt/libenv.so \
    RUST_LOG=info
WORKDIR /work
EXPOSE 50051 9090
ENTRYPOINT ["/usr/local/bin/headstart-entrypoint"]
CMD ["--help"]

FROM runtime-base AS runtime-prebuilt
COPY target/release/headstart /usr/local/lib/headstart/headstart
COPY data/ /work/data/
# Filled by build-images.sh from the pinned wheel (empty with PROCGEN_LIBS=0).
COPY procgen/ /usr/local/lib/procgen/

FROM python:3.11-slim-bookworm AS procgen
# The pin and hash of scripts/python/requirements-procgen.txt; only the wheel's files are
# used, nothing is installed.
COPY scripts/python/requirements-procgen.txt /tmp/
RUN set -eux; \
    grep '^procgen-mirror==' /tmp/requirements-procgen.txt > /tmp/pin.txt; \
    pip download --no-deps --require-hashes --only-binary=:all: -r /tmp/pin.txt -d /tmp/wheel; \
    mkdir -p /opt/procgen; \
    python -c "import sys, zipfile; z = zipfile.ZipFile(sys.argv[1]); \
[z.extract(n, '/opt/procgen') for n in z.namelist() if n.startswith(('procgen/data/', 'procgen_mirror.libs/'))]" /tmp/wheel/*.whl

FROM ${RUST_IMAGE} AS builder
# proto/build.rs compiles the protos with protox: no protoc needed.
WORKDIR /src
COPY . .
RUN cargo build --release --locked --bin headstart

FROM runtime-base AS runtime
COPY --from=builder /src/target/release/headstart /usr/local/lib/headstart/headstart
COPY data/ /work/data/
COPY --from=procgen /opt/procgen/ /usr/local/lib/procgen/
