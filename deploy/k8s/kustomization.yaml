# kubectl apply -k deploy/k8s   (then set the image and the keys: README.md)
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: fleetcal
resources:
  - namespace.yaml
  - config.yaml
  - curve-secret.yaml
  - segments-pvc.yaml
  - scheduler.yaml
  - worker.yaml
  - nightly-cronjob.yaml
images:
  - name: registry.example.com/fleetcal
    newTag: 0.1.0
