apiVersion: v1
kind: Namespace
metadata:
  name: fleetcal
  labels:
    app.kubernetes.io/part-of: fleetcal
