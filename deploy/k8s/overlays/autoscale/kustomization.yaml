# Actors scaled by a HorizontalPodAutoscaler on their CPU use, 2 to 16 pods. The actors
# run async (a sync learner waits for every actor's chunk of a version) and lease ids from
# 0..15, HEADSTART_ACTORS = the autoscaler's maxReplicas.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - ../../base
  - actor-hpa.yaml
configMapGenerator:
  - name: headstart-env
    behavior: merge
    literals:
      - HEADSTART_ACTORS=16
      - HEADSTART_MODE=async
