# Docker Swarm additions to docker-compose.yml (deploy/README.md, "Several hosts"):
#   docker stack deploy -c docker-compose.yml -c docker-stack.yml headstart
# Actors on any node reach the buffer server over gRPC on the stack's overlay network.
# Each actor task takes its slot number as its actor id: unique across nodes (the flock
# claim of a single host does not span nodes).
version: "3.8"

services:
  buffer-server:
    deploy:
      replicas: 1
      placement:
        constraints: ["node.labels.headstart.buffer == true"]
      restart_policy: { condition: any, delay: 2s }

  learner:
    deploy:
      replicas: 1
      placement:
        constraints: ["node.labels.headstart.learner == true"]
      restart_policy: { condition: any, delay: 2s }

  actor:
    environment:
      HEADSTART_ACTOR_ID: "{{.Task.Slot}}"
    deploy:
      mode: replicated
      replicas: ${HEADSTART_ACTORS:-2}
      restart_policy: { condition: any, delay: 2s }

networks:
  default:
    driver: overlay
    attachable: true
