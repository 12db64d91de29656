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
set -euo pipefail
cd "$(dirname "$0")/.."
FLEETCAL=${FLEETCAL:-build/fleetcal}
OUT=${1:-fleetcal-study}
shift || true
PROCS=${PROCS:-$(nproc)}
common=(--out "$OUT" --ablation --threads 1 "$@")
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
