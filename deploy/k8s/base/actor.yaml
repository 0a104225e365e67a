# The actors: a Deployment (`kubectl scale deployment/headstart-actor --replicas=N`, with
# HEADSTART_ACTORS = N in headstart-env). Pods have no ordinal, so each leases its actor id
# from the buffer server (HEADSTART_ACTOR_ID=lease, held by the pod's name): the lowest
# free id, kept while the actor heartbeats; a deleted pod's id goes to its replacement
# after the server's lease timeout.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: headstart-actor
spec:
  replicas: 2
  selector:
    matchLabels:
      app.kubernetes.io/component: actor
  template:
    metadata:
      labels:
        app.kubernetes.io/component: actor
    spec:
      containers:
        - name: actor
          image: headstart
          imagePullPolicy: IfNotPresent
          args: ["actor"]
          envFrom:
            - configMapRef:
                name: headstart-env
          env:
            - name: HEADSTART_ACTOR_ID
              value: lease
            - name: HEADSTART_LEASE_HOLDER
              valueFrom:
                fieldRef:
                  fieldPath: metadata.name
          resources:
            requests:
              cpu: "1"
              memory: 512Mi
          volumeMounts:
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
