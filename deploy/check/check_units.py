#!/usr/bin/env python3
"""Parses the systemd units of a folder and checks what systemd-analyze does
not: known sections and keys, and that each ExecStart is a real fleetcal
command line (subcommand and options of DESIGN.md); the worker template
passes its instance as the GPU (`--device cuda:%i`); timers name a unit that
exists. Also the fallback when systemd-analyze cannot run.

usage: check_units.py UNIT_DIR"""

import os
import re
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import fleetcal_cli  # noqa: E402

KEYS = {
    "Unit": {"Description", "Documentation", "After", "Before", "Wants", "Requires",
             "BindsTo", "PartOf", "Conflicts", "OnFailure", "ConditionPathExists",
             "StartLimitIntervalSec", "StartLimitBurst"},
    "Service": {"Type", "User", "Group", "SupplementaryGroups", "Environment",
                "EnvironmentFile", "WorkingDirectory", "ExecStart", "ExecStartPre",
                "ExecStop", "ExecReload", "KillSignal", "KillMode", "TimeoutStopSec",
                "TimeoutStartSec", "Restart", "RestartSec", "LimitNOFILE",
                "StateDirectory", "StateDirectoryMode", "CacheDirectory", "LogsDirectory",
                "RuntimeDirectory", "NoNewPrivileges", "ProtectSystem", "ProtectHome",
                "PrivateTmp", "PrivateDevices", "ProtectKernelTunables",
                "ProtectControlGroups", "RestrictSUIDSGID", "ReadWritePaths",
                "ReadOnlyPaths", "DeviceAllow", "Nice", "CPUWeight", "MemoryMax"},
    "Timer": {"OnCalendar", "OnBootSec", "OnUnitActiveSec", "RandomizedDelaySec",
              "Persistent", "Unit", "AccuracySec"},
    "Install": {"WantedBy", "RequiredBy", "Alias", "Also", "DefaultInstance"},
}
REQUIRED = {".service": {"Unit": ["Description"], "Service": ["ExecStart"]},
            ".timer": {"Unit": ["Description"], "Timer": ["OnCalendar"], "Install": ["WantedBy"]}}


def parse(path):
    """[(section, key, value, line)] or raises ValueError naming the line."""
    entries, section, pending = [], None, ""
    with open(path, encoding="utf-8") as f:
        for number, raw in enumerate(f, 1):
            line = pending + raw.rstrip("\n")
            if line.endswith("\\"):
                pending = line[:-1] + " "
                continue
            pending = ""
            stripped = line.strip()
            if not stripped or stripped[0] in "#;":
                continue
            m = re.fullmatch(r"\[([A-Za-z]+)\]", stripped)
            if m:
                section = m.group(1)
                if section not in KEYS:
                    raise ValueError(f"{path}:{number}: unknown section [{section}]")
                continue
            if section is None:
                raise ValueError(f"{path}:{number}: a setting before any [Section]")
            key, eq, value = stripped.partition("=")
            if not eq or not key.strip():
                raise ValueError(f"{path}:{number}: not Key=Value: {stripped}")
            key = key.strip()
            if key not in KEYS[section]:
                raise ValueError(f"{path}:{number}: unknown key {key} in [{section}]")
            entries.append((section, key, value.strip(), number))
    return entries


def defined_variables(entries):
    names = set()
    for section, key, value, _ in entries:
        if key == "Environment":
            for assignment in value.split():
                names.add(assignment.split("=", 1)[0].strip('"'))
    return names


def check_unit(path, names):
    problems = []
    base = os.path.basename(path)
    suffix = os.path.splitext(base)[1]
    try:
        entries = parse(path)
    except ValueError as e:
        return [str(e)]
    present = {(s, k) for s, k, _, _ in entries}
    for section, keys in REQUIRED.get(suffix, {}).items():
        for key in keys:
            if (section, key) not in present:
                problems.append(f"{base}: missing {key}= in [{section}]")
    variables = defined_variables(entries)
    for section, key, value, number in entries:
        where = f"{base}:{number}"
        if key == "ExecStart":
            if not value.startswith("/"):
                problems.append(f"{where}: ExecStart must be an absolute path")
            words = fleetcal_cli.split_fleetcal(value)
            if words is None:
                problems.append(f"{where}: ExecStart does not run fleetcal")
                continue
            sub, options, found = fleetcal_cli.check_command(words, where)
            problems += found
            for var in re.findall(r"\$\{?([A-Za-z_][A-Za-z0-9_]*)", value):
                if var not in variables and not var.endswith("_OPTS"):
                    problems.append(f"{where}: ${var} is not set by an Environment= line")
            if base.endswith("@.service") and sub == "worker":
                if options.get("--device") != "cuda:%i":
                    problems.append(f"{where}: a worker template must pass --device cuda:%i")
        if key == "Unit" and section == "Timer" and value not in names:
            problems.append(f"{where}: timer starts {value}, which is not in this folder")
    return problems


def main():
    if len(sys.argv) != 2:
        print(__doc__)
        return 2
    folder = sys.argv[1]
    names = set(os.listdir(folder))
    problems = []
    units = sorted(n for n in names if n.endswith((".service", ".timer")))
    if not units:
        problems.append(f"{folder}: no units")
    for name in units:
        found = check_unit(os.path.join(folder, name), names)
        problems += found
        print(("FAIL " if found else "ok   ") + name + " (parser)")
    for p in problems:
        print("  " + p)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
