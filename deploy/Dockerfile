# headstart images. Stages:
#   builder           Rust toolchain, builds target/release/headstart from the sources
#   runtime-base      slim Debian 12 + the system libraries Procgen needs + entrypoint
#   runtime-prebuilt  runtime-base + a binary built on the host (deploy/build-images.sh)
#   runtime           runtime-base + the builder's binary (the default target)
#
# With a registry:   docker build -f deploy/Dockerfile -t headstart:latest .
# Without one:       deploy/build-images.sh   (builds on the host, bootstraps the base)
#
# The binary links against glibc of Debian 12, so every base here is bookworm.
ARG BASE_IMAGE=debian:bookworm-slim
ARG RUST_IMAGE=rust:1.95-slim-bookworm

FROM ${BASE_IMAGE} AS runtime-base
# The binary links libfontconfig (plot rendering). Procgen's libenv.so needs libGL and
# GLib; set PROCGEN_LIBS=0 for a MiniGrid-only image. (The Python package procgen-mirror
# that ships libenv.so is not installed here.) Same list as deploy/build-images.sh.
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
    RUST_LOG=info
WORKDIR /work
EXPOSE 50051 9090
ENTRYPOINT ["/usr/local/bin/headstart-entrypoint"]
CMD ["--help"]

FROM runtime-base AS runtime-prebuilt
COPY target/release/headstart /usr/local/lib/headstart/headstart
COPY data/ /work/data/

FROM ${RUST_IMAGE} AS builder
# proto/build.rs compiles the protos with protox: no protoc needed.
WORKDIR /src
COPY . .
RUN cargo build --release --locked --bin headstart

FROM runtime-base AS runtime
COPY --from=builder /src/target/release/headstart /usr/local/lib/headstart/headstart
COPY data/ /work/data/
