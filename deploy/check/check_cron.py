#!/usr/bin/env python3
"""Checks /etc/cron.d files: Debian's cron ignores a file whose name has a dot
and a last line without a newline; each job line needs five valid time fields,
a user and a command (an unescaped % ends the command); the command must be a
real fleetcal command line.

usage: check_cron.py FILE..."""

import os
import re
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import fleetcal_cli  # noqa: E402

RANGES = [(0, 59), (0, 23), (1, 31), (1, 12), (0, 7)]
NAMES = [None, None, None,
         ["jan", "feb", "mar", "apr", "may", "jun", "jul", "aug", "sep", "oct", "nov", "dec"],
         ["sun", "mon", "tue", "wed", "thu", "fri", "sat"]]


def valid_field(field, index):
    lo, hi = RANGES[index]
    names = NAMES[index]
    for part in field.split(","):
        base, slash, step = part.partition("/")
        if slash and not (step.isdigit() and int(step) > 0):
            return False
        if base == "*":
            continue
        bounds = base.split("-")
        if len(bounds) > 2:
            return False
        values = []
        for b in bounds:
            if b.isdigit():
                values.append(int(b))
            elif names and b.lower() in names:
                values.append(names.index(b.lower()) + (1 if index == 3 else 0))
            else:
                return False
        if any(v < lo or v > hi for v in values) or (len(values) == 2 and values[0] > values[1]):
            return False
    return True


def check_file(path):
    problems = []
    name = os.path.basename(path)
    if not re.fullmatch(r"[A-Za-z0-9_-]+", name):
        problems.append(f"{name}: cron.d ignores files whose names are not [A-Za-z0-9_-]+")
    with open(path, encoding="utf-8") as f:
        text = f.read()
    if not text.endswith("\n"):
        problems.append(f"{name}: the last line must end with a newline or cron drops it")
    jobs = 0
    for number, line in enumerate(text.splitlines(), 1):
        where = f"{name}:{number}"
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        if re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*\s*=.*", stripped):
            continue
        fields = stripped.split(None, 6)
        if stripped.startswith("@"):
            problems.append(f"{where}: use the five time fields, not a @shortcut")
            continue
        if len(fields) < 7:
            problems.append(f"{where}: a job needs 5 time fields, a user and a command")
            continue
        for i in range(5):
            if not valid_field(fields[i], i):
                problems.append(f"{where}: time field {i + 1} '{fields[i]}' is not valid")
        command = fields[6]
        if re.search(r"(?<!\\)%", command):
            problems.append(f"{where}: an unescaped % in the command (cron turns it into a newline)")
        words = fleetcal_cli.split_fleetcal(command.split(">")[0])
        if words is None:
            problems.append(f"{where}: the command does not run fleetcal")
        else:
            problems += fleetcal_cli.check_command(words, where)[2]
        jobs += 1
    if jobs == 0:
        problems.append(f"{name}: no job line")
    return problems


def main():
    if len(sys.argv) < 2:
        print(__doc__)
        return 2
    problems = []
    for path in sys.argv[1:]:
        found = check_file(path)
        print(("FAIL " if found else "ok   ") + os.path.basename(path) + " (cron)")
        problems += found
    for p in problems:
        print("  " + p)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
