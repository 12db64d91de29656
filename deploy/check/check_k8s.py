#!/usr/bin/env python3
"""Checks the Kubernetes manifests of a folder without a cluster (`kubectl
apply --dry-run=client` still needs an API server for discovery): every YAML
document parses, has a known kind with its apiVersion, and only fields of the
schema subset in k8s_schema.py with the right types; names, labels and
quantities are well formed; references resolve (selectors, Services to pods,
named ports, volumes, ConfigMaps, Secrets, claims, ConfigMap items); GPU
requests follow the extended-resource rules; and fleetcal's own rules hold:
one scheduler replica on a persistent volume, workers with one GPU each and
`--device cuda:0`, real fleetcal command lines, a valid CronJob schedule, a
kustomization that lists every manifest.

usage: check_k8s.py MANIFEST_DIR"""

import base64
import os
import re
import sys

import yaml

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import check_cron  # noqa: E402
import fleetcal_cli  # noqa: E402
from k8s_schema import KINDS, TOP, TYPES  # noqa: E402

DNS_LABEL = re.compile(r"[a-z0-9]([-a-z0-9]{0,61}[a-z0-9])?$")
DNS_SUBDOMAIN = re.compile(r"[a-z0-9]([-a-z0-9.]{0,251}[a-z0-9])?$")
LABEL_KEY = re.compile(r"([a-z0-9]([-a-z0-9.]*[a-z0-9])?/)?[A-Za-z0-9]([-A-Za-z0-9_.]{0,61}[A-Za-z0-9])?$")
LABEL_VALUE = re.compile(r"(([A-Za-z0-9][-A-Za-z0-9_.]{0,61})?[A-Za-z0-9])?$")
QUANTITY = re.compile(r"([0-9]+(\.[0-9]+)?)(m|k|M|G|T|P|E|Ki|Mi|Gi|Ti|Pi|Ei)?$")
SUFFIX = {"": 1, "m": 1e-3, "k": 1e3, "M": 1e6, "G": 1e9, "T": 1e12, "P": 1e15, "E": 1e18,
          "Ki": 2**10, "Mi": 2**20, "Gi": 2**30, "Ti": 2**40, "Pi": 2**50, "Ei": 2**60}
GPU = "nvidia.com/gpu"


def quantity(value):
    m = QUANTITY.match(str(value))
    return float(m.group(1)) * SUFFIX[m.group(3) or ""] if m else None


class Checker:
    def __init__(self):
        self.problems = []

    def fail(self, where, message):
        self.problems.append(f"{where}: {message}")

    # --- the schema walk --------------------------------------------------
    def check_type(self, value, spec, where):
        if spec == "any":
            return
        if isinstance(spec, list):
            if not isinstance(value, list):
                return self.fail(where, f"must be a list, got {type(value).__name__}")
            for i, item in enumerate(value):
                self.check_type(item, spec[0], f"{where}[{i}]")
            return
        if spec == "str":
            if not isinstance(value, str):
                self.fail(where, f"must be a string, got {value!r}")
        elif spec == "int":
            if not isinstance(value, int) or isinstance(value, bool):
                self.fail(where, f"must be an integer, got {value!r}")
        elif spec == "bool":
            if not isinstance(value, bool):
                self.fail(where, f"must be true or false, got {value!r}")
        elif spec == "intstr":
            if not isinstance(value, (int, str)) or isinstance(value, bool):
                self.fail(where, f"must be a number or a name, got {value!r}")
        elif spec == "quantity":
            if isinstance(value, bool) or quantity(value) is None:
                self.fail(where, f"'{value}' is not a Kubernetes quantity")
        elif spec in ("map", "map:quantity"):
            if not isinstance(value, dict):
                return self.fail(where, "must be a mapping")
            for k, v in value.items():
                if not isinstance(k, str):
                    self.fail(where, f"key {k!r} must be a string")
                if spec == "map" and not isinstance(v, str):
                    self.fail(f"{where}.{k}", f"must be a string (quote it), got {v!r}")
                if spec == "map:quantity":
                    self.check_type(v, "quantity", f"{where}.{k}")
        else:
            self.check_fields(value, TYPES[spec], where)

    def check_fields(self, value, fields, where):
        if not isinstance(value, dict):
            return self.fail(where, "must be a mapping")
        for key, item in value.items():
            if key not in fields:
                self.fail(where, f"unknown field '{key}'")
            else:
                self.check_type(item, fields[key], f"{where}.{key}")

    # --- one document -----------------------------------------------------
    def check_document(self, doc, where):
        if not isinstance(doc, dict):
            return self.fail(where, "a document must be a mapping")
        kind = doc.get("kind")
        if kind not in KINDS:
            return self.fail(where, f"unknown or missing kind {kind!r}")
        api, fields = KINDS[kind]
        if doc.get("apiVersion") != api:
            self.fail(where, f"{kind} needs apiVersion {api}, got {doc.get('apiVersion')!r}")
        self.check_fields(doc, {**TOP, **fields}, where)
        meta = doc.get("metadata") or {}
        name = meta.get("name", "")
        pattern = DNS_LABEL if kind in ("Service", "Namespace") else DNS_SUBDOMAIN
        if not isinstance(name, str) or not pattern.match(name):
            self.fail(where, f"metadata.name {name!r} is not a valid {kind} name")
        self.check_labels(meta.get("labels") or {}, f"{where}.metadata.labels")

    def check_labels(self, labels, where):
        if not isinstance(labels, dict):
            return
        for k, v in labels.items():
            if not LABEL_KEY.match(str(k)):
                self.fail(where, f"label key {k!r} is not valid")
            if not isinstance(v, str) or not LABEL_VALUE.match(v):
                self.fail(where, f"label value {v!r} of {k} is not valid")


def pod_spec(doc):
    spec = doc.get("spec") or {}
    if doc["kind"] == "CronJob":
        spec = ((spec.get("jobTemplate") or {}).get("spec") or {})
    template = spec.get("template") or {}
    return template, template.get("spec") or {}


def fleetcal_argv(container):
    """The fleetcal words a container runs, through `sh -c` or directly."""
    command = container.get("command") or []
    args = container.get("args") or []
    if command[-2:] == ["/bin/sh", "-c"] or command[-2:] == ["sh", "-c"]:
        line = " ".join(args)
        line = re.sub(r"^\s*exec\s+", "", line)
        return fleetcal_cli.split_fleetcal(line)
    words = command + args
    for i, w in enumerate(words):
        if w.endswith("fleetcal"):
            return words[i + 1:]
    return None


def check_all(folder):
    c = Checker()
    docs = []  # (where, doc)
    files = sorted(f for f in os.listdir(folder) if f.endswith((".yaml", ".yml")))
    kustomization = None
    for name in files:
        path = os.path.join(folder, name)
        try:
            with open(path, encoding="utf-8") as f:
                loaded = list(yaml.safe_load_all(f))
        except yaml.YAMLError as e:
            c.fail(name, f"YAML does not parse: {e}")
            continue
        if name == "kustomization.yaml":
            kustomization = loaded[0] if loaded else None
            continue
        for i, doc in enumerate(loaded):
            if doc is None:
                continue
            where = f"{name}#{i}({(doc.get('kind') if isinstance(doc, dict) else '?')}"
            where += f" {((doc.get('metadata') or {}).get('name') if isinstance(doc, dict) else '')})"
            c.check_document(doc, where)
            if isinstance(doc, dict) and doc.get("kind") in KINDS:
                docs.append((where, doc))
    if c.problems:
        return c.problems  # references are meaningless on a broken schema

    by_kind = {}
    for where, doc in docs:
        by_kind.setdefault(doc["kind"], {})[doc["metadata"]["name"]] = (where, doc)
    namespaces = {d["metadata"].get("namespace") for _, d in docs if d["kind"] != "Namespace"}
    if len(namespaces) != 1 or None in namespaces:
        c.fail(folder, f"every object needs the same metadata.namespace, got {namespaces}")
    elif namespaces.pop() not in by_kind.get("Namespace", {}):
        c.fail(folder, "the objects' namespace has no Namespace manifest")

    workloads = [(w, d) for w, d in docs if d["kind"] in ("Deployment", "StatefulSet", "CronJob")]
    pod_labels = {}
    for where, doc in workloads:
        check_workload(c, where, doc, by_kind)
        template, _ = pod_spec(doc)
        pod_labels[where] = ((template.get("metadata") or {}).get("labels") or {}, doc)

    for name, (where, svc) in by_kind.get("Service", {}).items():
        selector = svc["spec"].get("selector") or {}
        targets = [d for labels, d in pod_labels.values()
                   if selector and all(labels.get(k) == v for k, v in selector.items())]
        if not targets:
            c.fail(where, f"selector {selector} matches no pod template here")
        for port in svc["spec"].get("ports") or []:
            target = port.get("targetPort", port.get("port"))
            if isinstance(target, str):
                names = {p.get("name") for d in targets
                         for ct in pod_spec(d)[1].get("containers", [])
                         for p in ct.get("ports") or []}
                if target not in names:
                    c.fail(where, f"targetPort '{target}' is no container port of its pods")

    for name, (where, secret) in by_kind.get("Secret", {}).items():
        for key, value in (secret.get("data") or {}).items():
            try:
                base64.b64decode(value, validate=True)
            except Exception:  # noqa: BLE001 - any decoding failure is the finding
                c.fail(where, f"data.{key} is not base64 (use stringData for text)")

    check_fleetcal_roles(c, by_kind)
    check_kustomization(c, folder, files, kustomization)
    return c.problems


def check_workload(c, where, doc, by_kind):
    kind = doc["kind"]
    spec = doc["spec"]
    template, pod = pod_spec(doc)
    labels = (template.get("metadata") or {}).get("labels") or {}
    if kind != "CronJob":
        match = (spec.get("selector") or {}).get("matchLabels") or {}
        if not match:
            c.fail(where, "spec.selector.matchLabels is required")
        for k, v in match.items():
            if labels.get(k) != v:
                c.fail(where, f"selector {k}={v} does not match the pod template's labels")
        if pod.get("restartPolicy", "Always") != "Always":
            c.fail(where, f"{kind} pods must restart Always")
    else:
        schedule = str(spec.get("schedule", ""))
        fields = schedule.split()
        if len(fields) != 5 or not all(check_cron.valid_field(f, i) for i, f in enumerate(fields)):
            c.fail(where, f"schedule '{schedule}' is not a 5-field cron expression")
        if pod.get("restartPolicy") not in ("Never", "OnFailure"):
            c.fail(where, "a Job's pods need restartPolicy Never or OnFailure")
    containers = pod.get("containers") or []
    if not containers:
        c.fail(where, "the pod has no containers")
    volumes = {v.get("name"): v for v in pod.get("volumes") or []}
    claims = {t["metadata"]["name"] for t in spec.get("volumeClaimTemplates") or []}
    for t in spec.get("volumeClaimTemplates") or []:
        pvc = t.get("spec") or {}
        if not pvc.get("accessModes") or "storage" not in ((pvc.get("resources") or {}).get("requests") or {}):
            c.fail(where, f"volumeClaimTemplate {t['metadata']['name']} needs accessModes and a storage request")
    for vname, v in volumes.items():
        if "configMap" in v:
            ref = v["configMap"].get("name")
            if ref not in by_kind.get("ConfigMap", {}):
                c.fail(where, f"volume {vname}: ConfigMap {ref} is not defined here")
            else:
                data = by_kind["ConfigMap"][ref][1].get("data") or {}
                for item in v["configMap"].get("items") or []:
                    if item.get("key") not in data:
                        c.fail(where, f"volume {vname}: ConfigMap {ref} has no key {item.get('key')}")
        if "secret" in v and v["secret"].get("secretName") not in by_kind.get("Secret", {}):
            c.fail(where, f"volume {vname}: Secret {v['secret'].get('secretName')} is not defined here")
        if "persistentVolumeClaim" in v:
            claim = v["persistentVolumeClaim"].get("claimName")
            if claim not in by_kind.get("PersistentVolumeClaim", {}):
                c.fail(where, f"volume {vname}: claim {claim} is not defined here")
    seen = set()
    for ct in containers:
        cname = ct.get("name", "")
        cw = f"{where} container {cname}"
        if not DNS_LABEL.match(cname) or cname in seen:
            c.fail(cw, "container names must be unique DNS labels")
        seen.add(cname)
        if not ct.get("image"):
            c.fail(cw, "no image")
        port_names = set()
        for p in ct.get("ports") or []:
            if "containerPort" not in p:
                c.fail(cw, "a port without containerPort")
            if "name" in p:
                if len(p["name"]) > 15 or not DNS_LABEL.match(p["name"]):
                    c.fail(cw, f"port name {p['name']} must be a DNS label of at most 15 characters")
                port_names.add(p["name"])
        for probe_name in ("readinessProbe", "livenessProbe", "startupProbe"):
            probe = ct.get(probe_name) or {}
            for action in ("tcpSocket", "httpGet"):
                port = (probe.get(action) or {}).get("port")
                if isinstance(port, str) and port not in port_names:
                    c.fail(cw, f"{probe_name} uses port '{port}', which the container does not name")
        for m in ct.get("volumeMounts") or []:
            if m.get("name") not in volumes and m.get("name") not in claims:
                c.fail(cw, f"volumeMount {m.get('name')} has no volume")
            if not str(m.get("mountPath", "")).startswith("/"):
                c.fail(cw, f"volumeMount {m.get('name')} needs an absolute mountPath")
        for e in ct.get("envFrom") or []:
            ref = (e.get("configMapRef") or {}).get("name")
            if ref and ref not in by_kind.get("ConfigMap", {}):
                c.fail(cw, f"envFrom ConfigMap {ref} is not defined here")
        for e in ct.get("env") or []:
            if "name" not in e or ("value" not in e and "valueFrom" not in e):
                c.fail(cw, "an env entry needs a name and a value or valueFrom")
        res = ct.get("resources") or {}
        req, lim = res.get("requests") or {}, res.get("limits") or {}
        if GPU in req and req.get(GPU) != lim.get(GPU):
            c.fail(cw, f"{GPU} must be in limits and equal to its request (extended resource)")
        for r in ("cpu", "memory"):
            if r in req and r in lim and quantity(req[r]) > quantity(lim[r]):
                c.fail(cw, f"{r} request {req[r]} exceeds its limit {lim[r]}")
        argv = fleetcal_argv(ct)
        if argv is None:
            c.fail(cw, "the container does not run fleetcal")
        else:
            sub, options, found = fleetcal_cli.check_command(argv, cw)
            for p in found:
                c.problems.append(p)
            ct["_fleetcal"] = (sub, options)


def check_fleetcal_roles(c, by_kind):
    sts = by_kind.get("StatefulSet", {})
    schedulers = [(w, d) for w, d in sts.values()
                  if any(ct.get("_fleetcal", (None,))[0] == "scheduler"
                         for ct in pod_spec(d)[1].get("containers", []))]
    if len(schedulers) != 1:
        c.fail("manifests", "need exactly one StatefulSet that runs `fleetcal scheduler`")
    for where, d in schedulers:
        if d["spec"].get("replicas") != 1:
            c.fail(where, "the scheduler must have replicas: 1 (the store has one writer)")
        if d["spec"].get("serviceName") not in by_kind.get("Service", {}):
            c.fail(where, "serviceName must name a Service defined here")
        for ct in pod_spec(d)[1]["containers"]:
            sub, options = ct.get("_fleetcal", (None, {}))
            if sub != "scheduler":
                continue
            db = options.get("--db", "")
            claims = {t["metadata"]["name"] for t in d["spec"].get("volumeClaimTemplates") or []}
            on_claim = [m for m in ct.get("volumeMounts") or []
                        if m.get("name") in claims and db.startswith(m["mountPath"].rstrip("/") + "/")]
            if not on_claim:
                c.fail(where, f"--db {db} is not on a volumeClaimTemplate mount: the store would be lost")
    workers = 0
    for kind in ("Deployment", "StatefulSet"):
        for where, d in by_kind.get(kind, {}).values():
            for ct in pod_spec(d)[1].get("containers", []):
                sub, options = ct.get("_fleetcal", (None, {}))
                if sub != "worker":
                    continue
                workers += 1
                res = ct.get("resources") or {}
                if (res.get("limits") or {}).get(GPU) != 1 or (res.get("requests") or {}).get(GPU) != 1:
                    c.fail(where, f"a worker container must request and limit {GPU}: 1")
                if options.get("--device") != "cuda:0":
                    c.fail(where, "a one-GPU worker pod sees its GPU as cuda:0: use --device cuda:0")
    if workers == 0:
        c.fail("manifests", "no workload runs `fleetcal worker`")
    nightly = [(w, d) for w, d in by_kind.get("CronJob", {}).values()
               if any(ct.get("_fleetcal", (None,))[0] == "nightly"
                      for ct in pod_spec(d)[1].get("containers", []))]
    if not nightly:
        c.fail("manifests", "no CronJob runs `fleetcal nightly`")
    for where, d in nightly:
        _, pod = pod_spec(d)
        volumes = {v["name"]: v for v in pod.get("volumes") or []}
        for ct in pod["containers"]:
            suite = ct.get("_fleetcal", (None, {}))[1].get("--suite", "")
            mounted = False
            for m in ct.get("volumeMounts") or []:
                v = volumes.get(m["name"], {})
                if "configMap" in v and suite.startswith(m["mountPath"].rstrip("/") + "/"):
                    item = suite[len(m["mountPath"].rstrip("/")) + 1:]
                    items = v["configMap"].get("items")
                    keys = [i["path"] for i in items] if items else list(
                        (by_kind["ConfigMap"][v["configMap"]["name"]][1].get("data") or {}))
                    mounted = item in keys
            if suite and not mounted:
                c.fail(where, f"--suite {suite} is not a file of a mounted ConfigMap")
    if "Secret" not in by_kind:
        c.fail("manifests", "no Secret for the CURVE keys")


def check_kustomization(c, folder, files, kustomization):
    if kustomization is None:
        return
    listed = set(kustomization.get("resources") or [])
    manifests = {f for f in files if f != "kustomization.yaml"}
    for missing in sorted(manifests - listed):
        c.fail("kustomization.yaml", f"does not list {missing}")
    for extra in sorted(listed - manifests):
        c.fail("kustomization.yaml", f"lists {extra}, which does not exist")


def main():
    if len(sys.argv) != 2:
        print(__doc__)
        return 2
    problems = check_all(sys.argv[1])
    for p in problems:
        print("FAIL " + p)
    if not problems:
        print(f"ok   {sys.argv[1]}: every manifest passes the schema and reference checks")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
