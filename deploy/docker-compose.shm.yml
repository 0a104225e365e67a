# Shared-memory transport for actors on the buffer server's host, on top of
# docker-compose.yml: select it with COMPOSE_FILE=docker-compose.yml:docker-compose.shm.yml
# in deploy/.env (or -f twice). HEADSTART_SHM makes the buffer server bind the uplink
# (`buffer-server --shm NAME`) and every actor send its episodes and rollout chunks there
# (`actor --shm NAME`; heartbeats acknowledge them, weights and control stay on gRPC).
# The containers share one IPC namespace (so one /dev/shm,
# where the shm transport keeps its flock liveness files), one iceoryx2 directory
# (/tmp/iceoryx2) and the host's pid namespace (iceoryx2 judges dead nodes by pid).
# Actors on other hosts, and the learner, keep using gRPC. An actor joins the IPC namespace
# the buffer server has when the actor (re)starts: after restarting the buffer server,
# `docker compose up -d --force-recreate actor` puts running actors back in its namespace.
version: "3.8"

services:
  buffer-server:
    environment:
      HEADSTART_SHM: ${HEADSTART_SHM_NAME:-headstart}
    ipc: shareable
    pid: host
    shm_size: "1gb"
    volumes:
      - iceoryx2:/tmp/iceoryx2

  actor:
    environment:
      HEADSTART_SHM: ${HEADSTART_SHM_NAME:-headstart}
    ipc: "service:buffer-server"
    pid: host
    volumes:
      - iceoryx2:/tmp/iceoryx2

volumes:
  iceoryx2:
