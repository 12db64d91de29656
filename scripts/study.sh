#!/usr/bin/env bash
# The held-out science check of issue 6: 20 synthetic dusk segments (seed 300,
# streets neither the pretraining set nor its held-out lists contain), each
# self-calibrated and evaluated with the shipped tiny model, plus the Fig. 7
# ablation (pseudo-labels selected by raw confidence). The segments are split
# over PROCS processes of one torch thread each; results/ keeps every finished
# segment, so an interrupted run resumes where it stopped.
#
#   bash scripts/study.sh [OUT] [extra `fleetcal study` options]
#   FLEETCAL=build/fleetcal PROCS=2 bash scripts/study.sh study-out --segments 20
#
# The run config is scripts/study_tiny_model.json unless CONFIG names another
# (CONFIG= for the paper's defaults). It departs from the paper's defaults
# where the shipped tiny model needs it:
#   - conf_transform none: its confidences are near 1, so log C is ~0 and the
#     paper's absolute thresholds on log C would keep nothing;
#   - pair_graph swin-2: it cannot relate frames 30-90 apart (the complete
#     graph's far pairs); on the 20 segments its pretrained median ATE falls
#     from 26.7 to 21.1 m (collapsed trajectory: 29.7 m);
#   - calib_images 20: the calibration frames' alignment is the geometry of the
#     pseudo-labels, and with 10 frames (about 10 apart) it is little better
#     than a collapsed trajectory (the study's GA/1pt column: 0.7-1.0); 20
#     frames, about 5 apart, align better (the paper's Fig. 7d: more
#     calibration images help until the pair graph is well constrained).
set -euo pipefail
cd "$(dirname "$0")/.."
FLEETCAL=${FLEETCAL:-build/fleetcal}
OUT=${1:-fleetcal-study}
shift || true
PROCS=${PROCS:-$(nproc)}
CONFIG=${CONFIG-scripts/study_tiny_model.json}
common=(--out "$OUT" --ablation --threads 1 ${CONFIG:+--config "$CONFIG"} "$@")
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
