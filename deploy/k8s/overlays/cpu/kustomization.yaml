# Everything on CPUs: the base as it is (`kubectl apply -k deploy/k8s/overlays/cpu`).
# Put a site's own changes (image registry and tag, storage class, replicas) here.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - ../../base
