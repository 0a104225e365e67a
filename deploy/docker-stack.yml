# Docker Swarm additions to docker-compose.yml (deploy/README.md, "Several hosts"):
#   docker stack deploy -c docker-compose.yml -c docker-stack.yml headstart
# Actors on any node reach the buffer server over gRPC on the stack's overlay network.
# Each actor task takes its slot number as its actor id: unique across nodes (the flock
# claim of a single host does not span nodes). Every role addresses the buffer server as
# tasks.buffer-server, its task's own address on the overlay network, not the service's
# virtual IP: that needs IPVS in the host's kernel, which some hosts (scripts/swarm-test.sh's
# CI machine among them) do not have; with one replica the two reach the same process.
version: "3.8"

x-server: &server
  HEADSTART_SERVER: grpc://tasks.buffer-server:50051

services:
  buffer-server:
    environment: *server
    deploy:
      replicas: 1
      placement:
        constraints: ["node.labels.headstart.buffer == true"]
      restart_policy: { condition: any, delay: 2s }

  learner:
    environment: *server
    deploy:
      replicas: 1
      placement:
        constraints: ["node.labels.headstart.learner == true"]
      restart_policy: { condition: any, delay: 2s }

  actor:
    environment:
      <<: *server
      HEADSTART_ACTOR_ID: "{{.Task.Slot}}"
    deploy:
      mode: replicated
      replicas: ${HEADSTART_ACTORS:-2}
      restart_policy: { condition: any, delay: 2s }

networks:
  default:
    driver: overlay
    attachable: true
