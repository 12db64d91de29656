# Options and sample inputs shared by the scheduler, the workers and the
# nightly CronJob. Change the *_OPTS values to pass extra flags (the CURVE key
# options of `fleetcal keygen`, see deploy/README.md) without editing the
# workloads.
apiVersion: v1
kind: ConfigMap
metadata:
  name: fleetcal-config
  namespace: fleetcal
  labels:
    app.kubernetes.io/part-of: fleetcal
data:
  FLEETCAL_SCHEDULER: tcp://fleetcal-scheduler.fleetcal.svc.cluster.local:5555
  FLEETCAL_LOG_LEVEL: info
  # In a cluster the scheduler must bind all interfaces, which it does only
  # with CURVE keys (or --insecure on a trusted network): the keys of the
  # fleetcal-curve Secret, mounted at /etc/fleetcal/keys (deploy/README.md).
  FLEETCAL_SCHEDULER_OPTS: "--keys /etc/fleetcal/keys"
  FLEETCAL_WORKER_OPTS: "--keys /etc/fleetcal/keys"
  FLEETCAL_NIGHTLY_OPTS: "--keys /etc/fleetcal/keys"
  suite.txt: |
    # The nightly suite: SCENE_ID<TAB>PATH, paths as the workers see them.
    day-000	/data/segments/day/segment-000
    dusk-000	/data/segments/dusk/segment-000
    night-000	/data/segments/night/segment-000
    fog-000	/data/segments/fog/segment-000
  run.json: |
    {"calib_images": 10, "lora": {"rank": 16}, "train": {"epochs": 10}}
