apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: headstart-learner
spec:
  template:
    spec:
      # GPU nodes are commonly tainted so that only pods asking for a GPU land there.
      tolerations:
        - key: nvidia.com/gpu
          operator: Exists
          effect: NoSchedule
      containers:
        - name: learner
          image: headstart:cuda
          resources:
            requests:
              cpu: "2"
              memory: 8Gi
            limits:
              nvidia.com/gpu: 1
