#!/bin/bash
# fleetcal workers on a Slurm allocation: one worker per allocated GPU, each
# started by srun as its own task bound to its own GPU. Inside a task the GPU
# is cuda:0 (Slurm sets CUDA_VISIBLE_DEVICES per task).
#
#   FLEETCAL_SCHEDULER=tcp://sched-host:5555 sbatch deploy/slurm/fleetcal-workers.sbatch
#   sbatch --nodes=4 --gpus-per-node=8 --ntasks-per-node=8 deploy/slurm/fleetcal-workers.sbatch
#
# Workers are stateless: when the allocation ends or a node fails, the
# scheduler requeues their jobs once their leases run out.
#SBATCH --job-name=fleetcal-workers
#SBATCH --nodes=1
#SBATCH --gpus-per-node=4
#SBATCH --ntasks-per-node=4
#SBATCH --cpus-per-task=8
#SBATCH --mem-per-gpu=32G
#SBATCH --time=12:00:00
#SBATCH --output=fleetcal-workers-%j.out
# SIGTERM to every task 120 s before the time limit: the workers stop taking
# jobs and finish or hand back the ones they run (their drain) before SIGKILL.
#SBATCH --signal=TERM@120
set -euo pipefail

: "${FLEETCAL_SCHEDULER:?set FLEETCAL_SCHEDULER=tcp://HOST:5555 (the scheduler the workers join)}"
FLEETCAL_BIN=${FLEETCAL_BIN:-fleetcal}
FLEETCAL_SLOTS=${FLEETCAL_SLOTS:-1}
FLEETCAL_LOG_LEVEL=${FLEETCAL_LOG_LEVEL:-info}
export FLEETCAL_SCHEDULER FLEETCAL_BIN FLEETCAL_SLOTS FLEETCAL_LOG_LEVEL
export FLEETCAL_WORKER_OPTS=${FLEETCAL_WORKER_OPTS:-}

# One task per GPU of the allocation: nodes x GPUs per node.
gpus_per_node=${SLURM_GPUS_PER_NODE:-${SLURM_GPUS_ON_NODE:-1}}
gpus_per_node=${gpus_per_node##*:}  # "a100:4" -> 4
nodes=${SLURM_JOB_NUM_NODES:-1}
tasks=$((nodes * gpus_per_node))
echo "fleetcal-workers: ${tasks} workers (${nodes} nodes x ${gpus_per_node} GPUs) -> ${FLEETCAL_SCHEDULER}"

# Scratch per task on node-local disk; Slurm's TMPDIR when it sets one.
scratch_root=${TMPDIR:-/tmp}/fleetcal-${SLURM_JOB_ID:-local}
export scratch_root

# --gpus-per-task=1 with --gpu-bind=single:1 gives each task exactly one GPU;
# --kill-on-bad-exit=0: one failing worker does not take the others down.
# The task script is single-quoted on purpose: each task expands its own
# SLURM_PROCID.
# shellcheck disable=SC2016
srun --ntasks="${tasks}" --ntasks-per-node="${gpus_per_node}" --gpus-per-task=1 \
  --gpu-bind=single:1 --kill-on-bad-exit=0 --cpu-bind=cores \
  bash -c '
    set -euo pipefail
    export TMPDIR="${scratch_root}/task-${SLURM_PROCID}"
    mkdir -p "$TMPDIR"
    # shellcheck disable=SC2086  # FLEETCAL_WORKER_OPTS holds zero or more flags
    exec "$FLEETCAL_BIN" --log-level "$FLEETCAL_LOG_LEVEL" worker \
      --connect "$FLEETCAL_SCHEDULER" --device cuda:0 --slots "$FLEETCAL_SLOTS" \
      $FLEETCAL_WORKER_OPTS
  '
