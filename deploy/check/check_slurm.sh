#!/usr/bin/env bash
# Checks the Slurm batch script: `bash -n`, shellcheck where installed, and a
# dry run under a stand-in srun (runs the task command once per task with its
# SLURM_PROCID) and a stand-in fleetcal (records its arguments): two nodes of
# two GPUs must start four workers, each on cuda:0 of its own GPU binding,
# each with a command line fleetcal accepts.
#
# usage: check_slurm.sh SCRIPT
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
script=$(cd "$(dirname "$1")" && pwd)/$(basename "$1")

bash -n "$script"
echo "ok   bash -n $(basename "$script")"
if command -v shellcheck >/dev/null; then
  shellcheck "$script"
  echo "ok   shellcheck $(basename "$script")"
fi

tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
mkdir -p "$tmp/bin" "$tmp/calls"
cat >"$tmp/bin/srun" <<'FAKE'
#!/usr/bin/env bash
# Stand-in srun: records its options, then runs the command once per task.
printf '%s\n' "$@" >"$FAKE_CALLS/srun.args"
tasks=1
while (($#)); do
  case $1 in
    --ntasks=*) tasks=${1#--ntasks=}; shift ;;
    --*) shift ;;
    *) break ;;
  esac
done
for ((i = 0; i < tasks; i++)); do SLURM_PROCID=$i "$@"; done
FAKE
cat >"$tmp/bin/fleetcal" <<'FAKE'
#!/usr/bin/env bash
printf '%s\n' "$@" >"$FAKE_CALLS/worker.$SLURM_PROCID.args"
printf '%s\n' "$TMPDIR" >"$FAKE_CALLS/worker.$SLURM_PROCID.tmpdir"
FAKE
chmod +x "$tmp/bin/srun" "$tmp/bin/fleetcal"

PATH="$tmp/bin:$PATH" FAKE_CALLS="$tmp/calls" TMPDIR="$tmp" \
  FLEETCAL_SCHEDULER=tcp://sched.example:5555 SLURM_JOB_ID=42 \
  SLURM_JOB_NUM_NODES=2 SLURM_GPUS_PER_NODE=gpu:2 \
  FLEETCAL_WORKER_OPTS="" bash "$script" >"$tmp/out.txt"

fail=0
workers=$(find "$tmp/calls" -name 'worker.*.args' | wc -l)
if [[ $workers -ne 4 ]]; then echo "FAIL expected 4 workers, started $workers"; fail=1; fi
for opt in --ntasks=4 --gpus-per-task=1 --ntasks-per-node=2; do
  grep -qx -- "$opt" "$tmp/calls/srun.args" || { echo "FAIL srun without $opt"; fail=1; }
done
for f in "$tmp"/calls/worker.*.args; do
  CHECK_DIR="$here" python3 - "$f" <<'PY' || fail=1
import sys
import os
sys.path.insert(0, os.environ["CHECK_DIR"])
import fleetcal_cli
words = open(sys.argv[1]).read().split("\n")[:-1]
sub, options, problems = fleetcal_cli.check_command(words, sys.argv[1].rsplit("/", 1)[1])
if sub != "worker":
    problems.append(f"runs {sub}, not worker")
if options.get("--device") != "cuda:0":
    problems.append(f"--device {options.get('--device')}, not cuda:0")
if options.get("--connect") != "tcp://sched.example:5555":
    problems.append(f"--connect {options.get('--connect')}")
for p in problems:
    print("FAIL " + p)
sys.exit(1 if problems else 0)
PY
done
if [[ $(sort -u "$tmp"/calls/worker.*.tmpdir | wc -l) -ne 4 ]]; then
  echo "FAIL the workers share a scratch folder"; fail=1
fi
((fail == 0)) && echo "ok   dry run: 4 workers on 2 nodes x 2 GPUs, each fleetcal worker --device cuda:0"
exit $fail
