#!/usr/bin/env python3
"""Tests of the deploy checkers: the shipped files pass, and each mistake a
person could make in them (applied to a copy) is caught with its reason."""

import os
import shutil
import sys
import tempfile
import unittest

import yaml

HERE = os.path.dirname(os.path.abspath(__file__))
DEPLOY = os.path.dirname(HERE)
sys.path.insert(0, HERE)
import check_cron  # noqa: E402
import check_k8s  # noqa: E402
import check_units  # noqa: E402
import fleetcal_cli  # noqa: E402


class K8sTest(unittest.TestCase):
    def setUp(self):
        self.dir = tempfile.mkdtemp()
        for f in os.listdir(os.path.join(DEPLOY, "k8s")):
            shutil.copy(os.path.join(DEPLOY, "k8s", f), self.dir)

    def tearDown(self):
        shutil.rmtree(self.dir)

    def mutate(self, file, kind, change):
        path = os.path.join(self.dir, file)
        with open(path) as f:
            docs = list(yaml.safe_load_all(f))
        for doc in docs:
            if doc["kind"] == kind:
                change(doc)
        with open(path, "w") as f:
            yaml.safe_dump_all(docs, f)

    def assertFinds(self, text):
        problems = check_k8s.check_all(self.dir)
        self.assertTrue(any(text in p for p in problems), f"'{text}' not in {problems}")

    @staticmethod
    def container(doc):
        spec = doc["spec"]
        if doc["kind"] == "CronJob":
            spec = spec["jobTemplate"]["spec"]
        return spec["template"]["spec"]["containers"][0]

    def test_shipped_manifests_pass(self):
        self.assertEqual(check_k8s.check_all(os.path.join(DEPLOY, "k8s")), [])

    def test_unknown_field(self):
        self.mutate("worker.yaml", "Deployment",
                    lambda d: self.container(d).update(volumeMount=[]))
        self.assertFinds("unknown field 'volumeMount'")

    def test_wrong_type(self):
        self.mutate("scheduler.yaml", "StatefulSet", lambda d: d["spec"].update(replicas="1"))
        self.assertFinds("must be an integer")

    def test_wrong_api_version(self):
        self.mutate("nightly-cronjob.yaml", "CronJob", lambda d: d.update(apiVersion="batch/v1beta1"))
        self.assertFinds("CronJob needs apiVersion batch/v1")

    def test_bad_quantity(self):
        self.mutate("worker.yaml", "Deployment",
                    lambda d: self.container(d)["resources"]["requests"].update(memory="16GB"))
        self.assertFinds("is not a Kubernetes quantity")

    def test_selector_must_match_template(self):
        self.mutate("worker.yaml", "Deployment",
                    lambda d: d["spec"]["selector"]["matchLabels"].update(
                        {"app.kubernetes.io/name": "other"}))
        self.assertFinds("does not match the pod template's labels")

    def test_worker_needs_one_gpu_in_limits(self):
        self.mutate("worker.yaml", "Deployment",
                    lambda d: self.container(d)["resources"]["limits"].pop("nvidia.com/gpu"))
        self.assertFinds("must be in limits")

    def test_worker_device(self):
        def change(d):
            ct = self.container(d)
            ct["args"] = [ct["args"][0].replace("cuda:0", "cuda:1")]
        self.mutate("worker.yaml", "Deployment", change)
        self.assertFinds("use --device cuda:0")

    def test_single_scheduler_replica(self):
        self.mutate("scheduler.yaml", "StatefulSet", lambda d: d["spec"].update(replicas=2))
        self.assertFinds("replicas: 1")

    def test_store_on_the_claim(self):
        def change(d):
            ct = self.container(d)
            ct["args"] = [ct["args"][0].replace("/var/lib/fleetcal/fleetcal.db", "/tmp/fleetcal.db")]
        self.mutate("scheduler.yaml", "StatefulSet", change)
        self.assertFinds("not on a volumeClaimTemplate mount")

    def test_unknown_fleetcal_option(self):
        def change(d):
            ct = self.container(d)
            ct["args"] = [ct["args"][0].replace("--slots 1", "--slot 1")]
        self.mutate("worker.yaml", "Deployment", change)
        self.assertFinds("'worker' has no option --slot")

    def test_missing_secret(self):
        os.remove(os.path.join(self.dir, "curve-secret.yaml"))
        self.assertFinds("Secret fleetcal-curve is not defined here")
        self.assertFinds("does not exist")  # still listed by the kustomization

    def test_service_port_name(self):
        self.mutate("scheduler.yaml", "Service",
                    lambda d: d["spec"]["ports"][0].update(targetPort="zeromq"))
        self.assertFinds("targetPort 'zeromq'")

    def test_cron_schedule(self):
        self.mutate("nightly-cronjob.yaml", "CronJob", lambda d: d["spec"].update(schedule="0 25 * * *"))
        self.assertFinds("is not a 5-field cron expression")

    def test_suite_from_config_map(self):
        self.mutate("config.yaml", "ConfigMap", lambda d: d["data"].pop("suite.txt"))
        self.assertFinds("has no key suite.txt")

    def test_unquoted_config_value(self):
        self.mutate("config.yaml", "ConfigMap", lambda d: d["data"].update(FLEETCAL_WORKER_SLOTS=1))
        self.assertFinds("must be a string (quote it)")


class CronTest(unittest.TestCase):
    def write(self, name, text):
        path = os.path.join(self.dir, name)
        with open(path, "w") as f:
            f.write(text)
        return check_cron.check_file(path)

    def setUp(self):
        self.dir = tempfile.mkdtemp()

    def tearDown(self):
        shutil.rmtree(self.dir)

    def test_shipped_cron_passes(self):
        self.assertEqual(check_cron.check_file(os.path.join(DEPLOY, "cron", "fleetcal-nightly")), [])

    def test_mistakes(self):
        good = "0 2 * * * fleetcal fleetcal nightly --suite /s.txt\n"
        self.assertEqual(self.write("ok", good), [])
        self.assertTrue(any("not [A-Za-z0-9_-]+" in p for p in self.write("x.cron", good)))
        self.assertTrue(any("newline" in p for p in self.write("a", good.rstrip("\n"))))
        self.assertTrue(any("field 2" in p for p in self.write("b", good.replace(" 2 ", " 24 "))))
        self.assertTrue(any("user and a command" in p for p in self.write("c", "0 2 * * * fleetcal\n")))
        self.assertTrue(any("unescaped %" in p
                            for p in self.write("d", good.replace("/s.txt", "/s-$(date +%F).txt"))))
        self.assertTrue(any("without --suite" in p
                            for p in self.write("e", "0 2 * * * fleetcal fleetcal nightly\n")))
        self.assertTrue(check_cron.valid_field("*/15", 0))
        self.assertTrue(check_cron.valid_field("mon-fri", 4))
        self.assertFalse(check_cron.valid_field("5-1", 1))


class UnitsTest(unittest.TestCase):
    def test_shipped_units_pass(self):
        folder = os.path.join(DEPLOY, "systemd")
        names = set(os.listdir(folder))
        for name in names:
            self.assertEqual(check_units.check_unit(os.path.join(folder, name), names), [], name)

    def test_parser_finds_mistakes(self):
        folder = os.path.join(HERE, "testdata", "units-bad-key")
        names = set(os.listdir(folder))
        problems = check_units.check_unit(os.path.join(folder, "fleetcal-bad@.service"), names)
        self.assertTrue(any("unknown key ExecStrat" in p for p in problems), problems)
        with tempfile.TemporaryDirectory() as d:
            path = os.path.join(d, "fleetcal-worker@.service")
            with open(path, "w") as f:
                f.write("[Unit]\nDescription=x\n[Service]\n"
                        "ExecStart=/usr/local/bin/fleetcal worker --connect $NOPE --device cuda:0\n")
            problems = check_units.check_unit(path, {"fleetcal-worker@.service"})
            self.assertTrue(any("--device cuda:%i" in p for p in problems), problems)
            self.assertTrue(any("$NOPE is not set" in p for p in problems), problems)


class SamplesTest(unittest.TestCase):
    """The samples agree with the units and with each other (the run config
    and suite parsers themselves are exercised by deploy_config_test)."""

    def test_env_file_matches_the_units(self):
        import re
        with open(os.path.join(DEPLOY, "config", "fleetcal.env")) as f:
            env = {line.split("=", 1)[0] for line in f if re.match(r"[A-Z_]+=", line)}
        used = set()
        folder = os.path.join(DEPLOY, "systemd")
        for name in os.listdir(folder):
            with open(os.path.join(folder, name)) as f:
                text = f.read()
            used |= set(re.findall(r"\$\{?([A-Z_][A-Z0-9_]*)", text))
            used |= set(re.findall(r"^Environment=([A-Z_][A-Z0-9_]*)=", text, re.M))
        used = {v for v in used if v.startswith("FLEETCAL_")}  # TMPDIR, CUDA_CACHE_PATH, ...
        self.assertEqual(env - used, set(), "fleetcal.env sets variables no unit reads")
        self.assertEqual(used - env, set(), "units read variables fleetcal.env does not document")

    def test_config_map_samples(self):
        import json
        with open(os.path.join(DEPLOY, "k8s", "config.yaml")) as f:
            data = yaml.safe_load(f)["data"]
        with open(os.path.join(DEPLOY, "config", "run.json")) as f:
            sample = json.load(f)

        def keys_within(value, reference, path):
            for k, v in value.items():
                self.assertIn(k, reference, f"run.json key {path}{k} is not in config/run.json")
                if isinstance(v, dict):
                    keys_within(v, reference[k], f"{path}{k}.")
        keys_within(json.loads(data["run.json"]), sample, "")
        lines = [l for l in data["suite.txt"].splitlines() if l and not l.startswith("#")]
        self.assertTrue(lines)
        for line in lines:
            scene, tab, path = line.partition("\t")
            self.assertTrue(tab and scene and path.startswith("/data/"), line)


class CliTest(unittest.TestCase):
    def test_command_lines(self):
        sub, opts, problems = fleetcal_cli.check_command(
            ["--log-level", "info", "worker", "--connect", "tcp://h:5555", "--device=cuda:1",
             "$FLEETCAL_WORKER_OPTS"], "x")
        self.assertEqual((sub, problems), ("worker", []))
        self.assertEqual(opts["--device"], "cuda:1")
        self.assertTrue(fleetcal_cli.check_command(["wrker"], "x")[2])
        self.assertTrue(fleetcal_cli.check_command(["scheduler", "--db"], "x")[2])
        self.assertTrue(fleetcal_cli.check_command(["--verbose", "scheduler", "--db", "a",
                                                    "--bind", "b"], "x")[2])


if __name__ == "__main__":
    unittest.main()
