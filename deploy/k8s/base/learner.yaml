# The learner: one replica; it checkpoints every update into /runs/k8s/checkpoints on its
# PersistentVolumeClaim and a restarted pod resumes from there.
apiVersion: v1
kind: Service
metadata:
  name: headstart-learner
spec:
  clusterIP: None
  selector:
    app.kubernetes.io/component: learner
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: headstart-learner
spec:
  serviceName: headstart-learner
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/component: learner
  template:
    metadata:
      labels:
        app.kubernetes.io/component: learner
    spec:
      containers:
        - name: learner
          image: headstart
          imagePullPolicy: IfNotPresent
          args: ["learner"]
          envFrom:
            - configMapRef:
                name: headstart-env
          env:
            - name: HEADSTART_RUN_NAME
              value: k8s
          resources:
            requests:
              cpu: "2"
              memory: 4Gi
          volumeMounts:
            - name: runs
              mountPath: /runs
            - name: config
              mountPath: /etc/headstart
              readOnly: true
            - name: token
              mountPath: /run/secrets/headstart
              readOnly: true
      volumes:
        - name: config
          configMap:
            name: headstart-config
        - name: token
          secret:
            secretName: headstart-token
  volumeClaimTemplates:
    - metadata:
        name: runs
      spec:
        accessModes: ["ReadWriteOnce"]
        resources:
          requests:
            storage: 5Gi
