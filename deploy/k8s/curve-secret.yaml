# CURVE keys (Z85 text, as `fleetcal keygen` writes them). Do not commit real
# keys: create the Secret from the files instead, e.g.
#   kubectl -n fleetcal create secret generic fleetcal-curve \
#     --from-file=scheduler.key_secret --from-file=scheduler.key \
#     --from-file=worker.key_secret --from-file=worker.key \
#     --from-file=client.key_secret --from-file=client.key \
#     --from-file=allowed_keys
# The placeholders below only make the manifest set complete: the scheduler
# refuses them ("not a CURVE key") until the real Secret replaces this one.
apiVersion: v1
kind: Secret
metadata:
  name: fleetcal-curve
  namespace: fleetcal
  labels:
    app.kubernetes.io/part-of: fleetcal
type: Opaque
stringData:
  scheduler.key: REPLACE-with-fleetcal-keygen-output
  scheduler.key_secret: REPLACE-with-fleetcal-keygen-output
  worker.key: REPLACE-with-fleetcal-keygen-output
  worker.key_secret: REPLACE-with-fleetcal-keygen-output
  client.key: REPLACE-with-fleetcal-keygen-output
  client.key_secret: REPLACE-with-fleetcal-keygen-output
  # One public key per line: the workers and clients the scheduler admits.
  allowed_keys: REPLACE-with-fleetcal-keygen-output
