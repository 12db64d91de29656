# The segments every worker reads (DESIGN.md: a shared file system or a
# mounted bucket). Bind it to your NFS/CephFS/bucket-CSI storage class, or
# replace it with a claim that already exists under this name.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: fleetcal-segments
  namespace: fleetcal
  labels:
    app.kubernetes.io/part-of: fleetcal
spec:
  accessModes: ["ReadWriteMany"]
  resources:
    requests:
      storage: 1Ti
