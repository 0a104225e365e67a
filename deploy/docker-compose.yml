# headstart as a docker compose service (also a `docker stack deploy` stack: deploy/README.md).
#
#   deploy/build-images.sh                                   # image headstart:latest
#   HEADSTART_ACTORS=8 docker compose -f deploy/docker-compose.yml up -d --scale actor=8
#
# Config: deploy/headstart.toml, mounted into every container; HEADSTART_* variables of the
# shell (or of deploy/.env) override its keys. Transport: gRPC between containers by
# default; the shared-memory transport for actors on the buffer server's host is this file
# plus docker-compose.shm.yml (set COMPOSE_FILE in deploy/.env; see the README).
version: "3.8"

x-headstart: &headstart
  image: ${HEADSTART_IMAGE:-headstart:latest}
  build:
    context: ..
    dockerfile: deploy/Dockerfile
  init: true
  restart: unless-stopped
  volumes: &config-volume
    - ${HEADSTART_CONFIG_FILE:-./headstart.toml}:/etc/headstart/headstart.toml:ro
  environment: &environment
    HEADSTART_SERVER: grpc://buffer-server:50051
    HEADSTART_TOKEN: ${HEADSTART_TOKEN:-}
    HEADSTART_TASK: ${HEADSTART_TASK:-}
    HEADSTART_RNG: ${HEADSTART_RNG:-}
    HEADSTART_ACTION_ORDER: ${HEADSTART_ACTION_ORDER:-}
    HEADSTART_TRAIN_LEVELS: ${HEADSTART_TRAIN_LEVELS:-}
    HEADSTART_TEST_LEVELS: ${HEADSTART_TEST_LEVELS:-}
    HEADSTART_SEED: ${HEADSTART_SEED:-}
    HEADSTART_ENVS: ${HEADSTART_ENVS:-}
    HEADSTART_MODE: ${HEADSTART_MODE:-}
    HEADSTART_ACTORS: ${HEADSTART_ACTORS:-}
    HEADSTART_STEPS_PER_UPDATE: ${HEADSTART_STEPS_PER_UPDATE:-}
    HEADSTART_MAX_FRAMES: ${HEADSTART_MAX_FRAMES:-}
    HEADSTART_PRETRAIN_STEPS: ${HEADSTART_PRETRAIN_STEPS:-}
    HEADSTART_BC_BATCHES: ${HEADSTART_BC_BATCHES:-}
    HEADSTART_BC_BATCH_SIZE: ${HEADSTART_BC_BATCH_SIZE:-}
    HEADSTART_ROLLOUT_TIMEOUT_MS: ${HEADSTART_ROLLOUT_TIMEOUT_MS:-}
    HEADSTART_RUN_NAME: ${HEADSTART_RUN_NAME:-}
    HEADSTART_SHM: ${HEADSTART_SHM:-}
    HEADSTART_OVERRIDES: ${HEADSTART_OVERRIDES:-}
    RUST_LOG: ${RUST_LOG:-info}
  logging:
    driver: json-file
    options: { max-size: "20m", max-file: "3" }

services:
  buffer-server:
    <<: *headstart
    command: ["buffer-server"]
    environment:
      <<: *environment
      HEADSTART_METRICS: 0.0.0.0:9090
    volumes:
      - ${HEADSTART_CONFIG_FILE:-./headstart.toml}:/etc/headstart/headstart.toml:ro
      - data:/data
    ports:
      - "${HEADSTART_GRPC_PUBLISH:-127.0.0.1:50051}:50051"
      - "${HEADSTART_METRICS_PUBLISH:-127.0.0.1:9090}:9090"
    healthcheck:
      # exit 0 once the server answers over gRPC
      test: ["CMD", "headstart-entrypoint", "probe"]
      interval: 2s
      timeout: 5s
      retries: 5
      start_period: 5s

  learner:
    <<: *headstart
    command: ["learner"]
    depends_on:
      - buffer-server
    volumes:
      - ${HEADSTART_CONFIG_FILE:-./headstart.toml}:/etc/headstart/headstart.toml:ro
      - runs:/runs
    # GPU: uncomment (needs the NVIDIA container toolkit on the host).
    # deploy:
    #   resources:
    #     reservations:
    #       devices:
    #         - driver: nvidia
    #           count: 1
    #           capabilities: [gpu]

  actor:
    <<: *headstart
    command: ["actor"]
    depends_on:
      - buffer-server
    volumes:
      - ${HEADSTART_CONFIG_FILE:-./headstart.toml}:/etc/headstart/headstart.toml:ro
      # every actor of this host claims the lowest free id here (flock; see entrypoint.sh)
      - actor-ids:/run/headstart/ids

volumes:
  data:
  runs:
  actor-ids:
