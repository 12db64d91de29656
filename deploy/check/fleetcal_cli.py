"""The fleetcal command lines the deploy files may use (DESIGN.md "What a user
does"), shared by the unit, manifest, cron and Slurm checks: a deploy file
that calls a subcommand or an option that does not exist fails its test."""

import shlex

GLOBAL_OPTIONS = {"--log-level": True, "--log-json": False}  # name: takes a value
SUBCOMMANDS = {
    "scheduler": {"--db": True, "--bind": True, "--http": True, "--insecure": False, "--http-public": False,
                  "--keys": True, "--secret-key": True, "--allowed-keys": True},
    "worker": {"--connect": True, "--device": True, "--slots": True,
               "--keys": True, "--server-key": True, "--secret-key": True},
    "nightly": {"--suite": True, "--report": True, "--connect": True,
                "--keys": True, "--server-key": True, "--secret-key": True},
}
REQUIRED = {
    "scheduler": ["--db", "--bind"],
    "worker": ["--connect", "--device"],
    "nightly": ["--suite"],
}


def is_variable(word):
    """Words the deployment fills in: $VAR, ${VAR}, $(VAR) (Kubernetes)."""
    return word.startswith("$")


def check_command(words, where):
    """Returns (subcommand, {option: value}, problems) for argv words after the
    binary. Words that are only a variable (extra options from the
    environment, e.g. $FLEETCAL_WORKER_OPTS) are allowed after the options."""
    problems = []
    i = 0
    while i < len(words) and words[i].startswith("--"):
        name = words[i].split("=", 1)[0]
        if name not in GLOBAL_OPTIONS:
            problems.append(f"{where}: unknown global option {name}")
        i += 2 if GLOBAL_OPTIONS.get(name) and "=" not in words[i] else 1
    if i >= len(words):
        return None, {}, problems + [f"{where}: no fleetcal subcommand"]
    sub = words[i]
    if sub not in SUBCOMMANDS:
        return sub, {}, problems + [f"{where}: unknown subcommand '{sub}'"]
    known = SUBCOMMANDS[sub]
    options = {}
    i += 1
    while i < len(words):
        word = words[i]
        if is_variable(word) and word.rstrip("}").rstrip(")").endswith("_OPTS"):
            i += 1
            continue
        if not word.startswith("--"):
            problems.append(f"{where}: unexpected argument '{word}' to {sub}")
            i += 1
            continue
        name, eq, value = word.partition("=")
        if name not in known:
            problems.append(f"{where}: '{sub}' has no option {name}")
            i += 1
            continue
        if known[name] and not eq:
            if i + 1 >= len(words):
                problems.append(f"{where}: {name} needs a value")
                break
            value = words[i + 1]
            i += 1
        options[name] = value
        i += 1
    for name in REQUIRED[sub]:
        if name not in options:
            problems.append(f"{where}: '{sub}' without {name}")
    return sub, options, problems


def split_fleetcal(command_line):
    """argv words after the first word that names the fleetcal binary, or None."""
    words = shlex.split(command_line)
    for i, word in enumerate(words):
        if word == "fleetcal" or word.endswith("/fleetcal") or word in ('"$FLEETCAL_BIN"', "$FLEETCAL_BIN", "${FLEETCAL_BIN}"):
            return words[i + 1:]
    return None
