# The learner on one NVIDIA GPU (needs the NVIDIA device plugin on the cluster, and an
# image whose binary was built with `--features headstart-learner/cuda`, tagged
# headstart:cuda; the CPU image's learner does not use a GPU). Buffer server and actors
# stay on CPUs.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - ../../base
patches:
  - path: learner-gpu.yaml
