# Docker Swarm additions to docker-compose.yml (deploy/README.md, "Several hosts"):
#   docker stack deploy -c docker-compose.yml -c docker-stack.yml headstart
# Actors on any node reach the buffer server over gRPC on the stack's overlay network.
# Each actor task takes its slot number as its actor id: unique across nodes (the flock
# claim of a single host does not span nodes). Every role addresses the buffer server as
# tasks.buffer-server, its task's own address on the overlay network, not the service's
# virtual IP: that needs IPVS in the host's kernel, which some hosts (scripts/swarm-test.sh's
# CI machine among them) do not have; with one replica the two reach the same process.
#
# TLS is on: traffic between nodes crosses networks the stack does not own. Make the
# certificates once, into deploy/tls (or $HEADSTART_TLS_DIR), before the first deploy:
#   headstart certs --out deploy/tls --hosts tasks.buffer-server,127.0.0.1
# (the server's certificate must name tasks.buffer-server, the address every role dials, and
# 127.0.0.1, which its health probe dials). Swarm turns the files into secrets, mounted
# read-only under /run/secrets; the server gets its certificate and key, every role the CA.
# A secret made from a file cannot change while the stack uses it: for new certificates,
# remove the stack (or give the secrets new names) and deploy again.
version: "3.8"

x-server: &server
  HEADSTART_SERVER: grpcs://tasks.buffer-server:50051
  HEADSTART_TLS_CA: /run/secrets/headstart_tls_ca

services:
  buffer-server:
    environment:
      <<: *server
      HEADSTART_TLS_CERT: /run/secrets/headstart_tls_server_cert
      HEADSTART_TLS_KEY: /run/secrets/headstart_tls_server_key
    secrets: [headstart_tls_ca, headstart_tls_server_cert, headstart_tls_server_key]
    deploy:
      replicas: 1
      placement:
        constraints: ["node.labels.headstart.buffer == true"]
      restart_policy: { condition: any, delay: 2s }

  learner:
    environment: *server
    secrets: [headstart_tls_ca]
    deploy:
      replicas: 1
      placement:
        constraints: ["node.labels.headstart.learner == true"]
      restart_policy: { condition: any, delay: 2s }

  actor:
    environment:
      <<: *server
      HEADSTART_ACTOR_ID: "{{.Task.Slot}}"
    secrets: [headstart_tls_ca]
    deploy:
      mode: replicated
      replicas: ${HEADSTART_ACTORS:-2}
      restart_policy: { condition: any, delay: 2s }

networks:
  default:
    driver: overlay
    attachable: true

secrets:
  headstart_tls_ca:
    file: ${HEADSTART_TLS_DIR:-./tls}/ca.pem
  headstart_tls_server_cert:
    file: ${HEADSTART_TLS_DIR:-./tls}/server.pem
  headstart_tls_server_key:
    file: ${HEADSTART_TLS_DIR:-./tls}/server-key.pem
