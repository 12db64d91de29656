# GPU workers: one pod per GPU, each requesting exactly one; inside the pod
# that GPU is cuda:0. Scale with `kubectl scale deploy/fleetcal-worker`.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: fleetcal-worker
  namespace: fleetcal
  labels:
    app.kubernetes.io/name: fleetcal-worker
    app.kubernetes.io/part-of: fleetcal
spec:
  replicas: 4
  selector:
    matchLabels:
      app.kubernetes.io/name: fleetcal-worker
  strategy:
    type: RollingUpdate
    rollingUpdate:
      maxUnavailable: 1
      maxSurge: 0
  template:
    metadata:
      labels:
        app.kubernetes.io/name: fleetcal-worker
        app.kubernetes.io/part-of: fleetcal
    spec:
      # SIGTERM: the worker takes no new job and finishes or hands back its
      # running ones (60 s drain by default) before it exits.
      terminationGracePeriodSeconds: 90
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
      tolerations:
        - key: nvidia.com/gpu
          operator: Exists
          effect: NoSchedule
      containers:
        - name: worker
          image: registry.example.com/fleetcal:0.1.0
          command: ["/bin/sh", "-c"]
          args:
            - >-
              exec /usr/local/bin/fleetcal --log-level "$FLEETCAL_LOG_LEVEL" worker
              --connect "$FLEETCAL_SCHEDULER" --device cuda:0 --slots 1
              $FLEETCAL_WORKER_OPTS
          envFrom:
            - configMapRef:
                name: fleetcal-config
          env:
            - name: TMPDIR
              value: /scratch
          resources:
            requests:
              cpu: "4"
              memory: 16Gi
              nvidia.com/gpu: 1
            limits:
              memory: 32Gi
              nvidia.com/gpu: 1
          volumeMounts:
            - name: segments
              mountPath: /data
              readOnly: true
            - name: scratch
              mountPath: /scratch
            - name: curve
              mountPath: /etc/fleetcal/keys
              readOnly: true
      volumes:
        - name: segments
          persistentVolumeClaim:
            claimName: fleetcal-segments
            readOnly: true
        - name: scratch
          emptyDir:
            sizeLimit: 20Gi
        - name: curve
          secret:
            secretName: fleetcal-curve
            defaultMode: 0400
