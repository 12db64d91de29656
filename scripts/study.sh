#!/usr/bin/env bash
# The held-out science check of LoRA3D self-calibration: 20 synthetic segments
# of the target domain (seed 300: streets neither the pretraining set nor its
# held-out lists contain), each self-calibrated and evaluated with the shipped
# tiny model, plus the Fig. 7 ablation (pseudo-labels selected by raw
# confidence) and the DUSt3R-GT-FT upper bound (ground-truth labels at the
# selected pixels). The segments are split over PROCS processes of one torch
# thread each; results/ keeps every finished segment, so an interrupted run
# resumes where it stopped.
#
#   bash scripts/study.sh [OUT] [extra `fleetcal study` options]
#   FLEETCAL=build/fleetcal PROCS=2 bash scripts/study.sh study-out --segments 20
#
# The run config is scripts/study_config.json unless CONFIG names another
# (CONFIG= for the run config's defaults alone): the paper's defaults (log C,
# exclusion 0.5, cutoff 1.5 on the calibrated weights, 10 calibration images)
# with two choices of the study's own:
#   - pair_graph seq-2: each frame with its two successors, in time order, in
#     calibration and evaluation alike: frames 10 and 20 apart, inside the
#     gaps the shipped model was trained on (1-25, earlier frame first),
#     where the complete graph's pairs reach 90 frames (45-135 m) with
#     nothing in common;
#   - calib_sampling even: the calibration frames spaced like the test frames
#     (every 10th of the calibration split).
set -euo pipefail
cd "$(dirname "$0")/.."
FLEETCAL=${FLEETCAL:-build/fleetcal}
OUT=${1:-fleetcal-study}
shift || true
PROCS=${PROCS:-$(nproc)}
CONFIG=${CONFIG-scripts/study_config.json}
common=(--out "$OUT" --ablation --upper-bound --threads 1 ${CONFIG:+--config "$CONFIG"} "$@")
# The segments first, once, so the shards only read them.
"$FLEETCAL" study "${common[@]}" --prepare
pids=()
for ((k = 0; k < PROCS; k++)); do
  "$FLEETCAL" study "${common[@]}" --shard "$k/$PROCS" >"$OUT.shard$k.log" 2>&1 &
  pids+=($!)
done
rc=0
for p in "${pids[@]}"; do wait "$p" || rc=1; done
"$FLEETCAL" study "${common[@]}" --summary-only --json "$OUT/summary.json"
exit $rc
