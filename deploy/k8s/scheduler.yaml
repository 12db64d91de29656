# The scheduler: exactly one replica (the store has one writer), its SQLite
# database and blobs on a persistent volume that follows the pod.
apiVersion: v1
kind: Service
metadata:
  name: fleetcal-scheduler
  namespace: fleetcal
  labels:
    app.kubernetes.io/name: fleetcal-scheduler
    app.kubernetes.io/part-of: fleetcal
spec:
  # Headless: workers connect to the pod itself, so ZeroMQ's long-lived TCP
  # connections are not load-balanced or NATed by kube-proxy.
  clusterIP: None
  selector:
    app.kubernetes.io/name: fleetcal-scheduler
  ports:
    - name: zmq
      port: 5555
      targetPort: zmq
    - name: http
      port: 8080
      targetPort: http
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: fleetcal-scheduler
  namespace: fleetcal
  labels:
    app.kubernetes.io/name: fleetcal-scheduler
    app.kubernetes.io/part-of: fleetcal
spec:
  serviceName: fleetcal-scheduler
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: fleetcal-scheduler
  template:
    metadata:
      labels:
        app.kubernetes.io/name: fleetcal-scheduler
        app.kubernetes.io/part-of: fleetcal
    spec:
      # SIGTERM: the scheduler stops accepting, persists and exits 0.
      terminationGracePeriodSeconds: 60
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
      containers:
        - name: scheduler
          image: registry.example.com/fleetcal:0.1.0
          command: ["/bin/sh", "-c"]
          # sh expands the *_OPTS words (zero or more flags) from the ConfigMap.
          # --http-public: the web page and /metrics have no authentication
          # and serve artifacts: keep port 8080 inside the cluster (a
          # NetworkPolicy, or an ingress that authenticates).
          args:
            - >-
              exec /usr/local/bin/fleetcal --log-level "$FLEETCAL_LOG_LEVEL" scheduler
              --db /var/lib/fleetcal/fleetcal.db --bind tcp://0.0.0.0:5555
              --http 0.0.0.0:8080 --http-public $FLEETCAL_SCHEDULER_OPTS
          envFrom:
            - configMapRef:
                name: fleetcal-config
          ports:
            - name: zmq
              containerPort: 5555
            - name: http
              containerPort: 8080
          readinessProbe:
            tcpSocket:
              port: zmq
            periodSeconds: 5
          livenessProbe:
            tcpSocket:
              port: zmq
            initialDelaySeconds: 10
            periodSeconds: 10
            failureThreshold: 6
          resources:
            requests:
              cpu: "1"
              memory: 1Gi
            limits:
              memory: 4Gi
          volumeMounts:
            - name: store
              mountPath: /var/lib/fleetcal
            - name: curve
              mountPath: /etc/fleetcal/keys
              readOnly: true
      volumes:
        - name: curve
          secret:
            secretName: fleetcal-curve
            defaultMode: 0400
  volumeClaimTemplates:
    - metadata:
        name: store
      spec:
        # SQLite in WAL mode needs a local-disk file system (shared memory):
        # a block-backed ReadWriteOnce class, not NFS.
        accessModes: ["ReadWriteOnce"]
        resources:
          requests:
            storage: 50Gi
