# headstart on Kubernetes: the buffer server (StatefulSet + headless Service + PVC), the
# learner (StatefulSet + checkpoint PVC) and the actors (a Deployment; ids leased from the
# buffer server). Deploy an overlay, not this directory: deploy/README.md, "Kubernetes".
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: headstart
labels:
  - pairs:
      app.kubernetes.io/name: headstart
      app.kubernetes.io/part-of: headstart
    includeSelectors: true
resources:
  - namespace.yaml
  - buffer-server.yaml
  - learner.yaml
  - actor.yaml
configMapGenerator:
  # The run config (the format of configs/*.toml), mounted at HEADSTART_CONFIG.
  - name: headstart-config
    files:
      - headstart.toml
  # The entrypoint's settings, the same for every role (deploy/README.md lists them).
  - name: headstart-env
    literals:
      - HEADSTART_CONFIG=/etc/headstart/headstart.toml
      - HEADSTART_SERVER=grpc://headstart-buffer-server:50051
      - HEADSTART_TOKEN_FILE=/run/secrets/headstart/token
      # = the actor Deployment's replicas: it splits steps_per_update among the actors,
      # and actors lease ids 0 .. HEADSTART_ACTORS-1.
      - HEADSTART_ACTORS=2
      - RUST_LOG=info
images:
  - name: headstart
    newTag: latest
