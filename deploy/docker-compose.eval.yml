# Optional evaluator (actor --evaluator on the test levels, slots after every actor's):
#   docker compose -f docker-compose.yml -f docker-compose.eval.yml up -d
version: "3.8"

services:
  evaluator:
    image: ${HEADSTART_IMAGE:-headstart:latest}
    init: true
    restart: unless-stopped
    command: ["evaluator"]
    depends_on:
      - buffer-server
    environment:
      HEADSTART_SERVER: grpc://buffer-server:50051
      HEADSTART_TOKEN: ${HEADSTART_TOKEN:-}
      HEADSTART_TASK: ${HEADSTART_TASK:-}
      HEADSTART_ENVS: ${HEADSTART_ENVS:-}
      HEADSTART_SEED: ${HEADSTART_SEED:-}
      HEADSTART_TEST_LEVELS: ${HEADSTART_TEST_LEVELS:-}
      HEADSTART_OVERRIDES: ${HEADSTART_OVERRIDES:-}
    volumes:
      - ${HEADSTART_CONFIG_FILE:-./headstart.toml}:/etc/headstart/headstart.toml:ro
      - evaluator-ids:/run/headstart/ids

volumes:
  evaluator-ids:
