# The nightly regression suite at 02:00: submits, waits, compares with the
# last nightly, writes the HTML report; a regression fails the Job (exit 1),
# which is not retried (it would only find the same regression again).
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: fleetcal-reports
  namespace: fleetcal
  labels:
    app.kubernetes.io/part-of: fleetcal
spec:
  accessModes: ["ReadWriteOnce"]
  resources:
    requests:
      storage: 1Gi
---
apiVersion: batch/v1
kind: CronJob
metadata:
  name: fleetcal-nightly
  namespace: fleetcal
  labels:
    app.kubernetes.io/name: fleetcal-nightly
    app.kubernetes.io/part-of: fleetcal
spec:
  schedule: "0 2 * * *"
  concurrencyPolicy: Forbid
  startingDeadlineSeconds: 3600
  successfulJobsHistoryLimit: 7
  failedJobsHistoryLimit: 7
  jobTemplate:
    spec:
      backoffLimit: 0
      activeDeadlineSeconds: 28800
      template:
        metadata:
          labels:
            app.kubernetes.io/name: fleetcal-nightly
            app.kubernetes.io/part-of: fleetcal
        spec:
          restartPolicy: Never
          securityContext:
            runAsNonRoot: true
            runAsUser: 10001
            runAsGroup: 10001
            fsGroup: 10001
          containers:
            - name: nightly
              image: registry.example.com/fleetcal:0.1.0
              command: ["/bin/sh", "-c"]
              args:
                - >-
                  exec /usr/local/bin/fleetcal --log-level "$FLEETCAL_LOG_LEVEL" nightly
                  --suite /etc/fleetcal/config/suite.txt --report /reports/report.html
                  $FLEETCAL_NIGHTLY_OPTS
              envFrom:
                - configMapRef:
                    name: fleetcal-config
              resources:
                requests:
                  cpu: 100m
                  memory: 256Mi
                limits:
                  memory: 1Gi
              volumeMounts:
                - name: config
                  mountPath: /etc/fleetcal/config
                  readOnly: true
                - name: reports
                  mountPath: /reports
                - name: segments
                  mountPath: /data
                  readOnly: true
                - name: curve
                  mountPath: /etc/fleetcal/keys
                  readOnly: true
          volumes:
            - name: config
              configMap:
                name: fleetcal-config
                items:
                  - key: suite.txt
                    path: suite.txt
                  - key: run.json
                    path: run.json
            - name: reports
              persistentVolumeClaim:
                claimName: fleetcal-reports
            - name: segments
              persistentVolumeClaim:
                claimName: fleetcal-segments
                readOnly: true
            - name: curve
              secret:
                secretName: fleetcal-curve
                defaultMode: 0400
