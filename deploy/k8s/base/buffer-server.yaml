# The buffer server: one replica (it holds the demos table and the rollout queue), its
# data directory (write-ahead log + snapshots) on a PersistentVolumeClaim, reached by the
# other roles at headstart-buffer-server:50051 through the headless Service.
apiVersion: v1
kind: Service
metadata:
  name: headstart-buffer-server
spec:
  clusterIP: None
  selector:
    app.kubernetes.io/component: buffer-server
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
    - name: metrics
      port: 9090
      targetPort: metrics
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: headstart-buffer-server
spec:
  serviceName: headstart-buffer-server
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/component: buffer-server
  template:
    metadata:
      labels:
        app.kubernetes.io/component: buffer-server
    spec:
      containers:
        - name: buffer-server
          image: headstart
          imagePullPolicy: IfNotPresent
          args: ["buffer-server"]
          envFrom:
            - configMapRef:
                name: headstart-env
          env:
            - name: HEADSTART_METRICS
              value: "0.0.0.0:9090"
          ports:
            - name: grpc
              containerPort: 50051
            - name: metrics
              containerPort: 9090
          # grpc.health.v1: the server reports headstart.v1.BufferServer SERVING once it
          # serves. Restoring a large write-ahead log takes a while: the startup probe
          # gives it 5 minutes before the liveness probe counts.
          startupProbe:
            grpc:
              port: 50051
            periodSeconds: 5
            failureThreshold: 60
          readinessProbe:
            grpc:
              port: 50051
              service: headstart.v1.BufferServer
            periodSeconds: 5
          livenessProbe:
            grpc:
              port: 50051
            periodSeconds: 10
            timeoutSeconds: 5
            failureThreshold: 6
          resources:
            requests:
              cpu: "1"
              memory: 2Gi
          volumeMounts:
            - name: data
              mountPath: /data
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
        name: data
      spec:
        accessModes: ["ReadWriteOnce"]
        resources:
          requests:
            storage: 10Gi
