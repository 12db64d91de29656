#!/usr/bin/env bash
# End to end on loopback (issue 6): a scheduler, two worker processes, three
# synthetic segments, the real calibrate and evaluate jobs with a tiny model.
# Checks: every job succeeds; each scene has an adapter whose checksum verifies
# on pull; metrics of both variants are in the store; the stored ATE of each
# evaluate job equals the ATE recomputed from its stored trajectory and the
# ground truth; `fleetcal store check` passes; a group submit (--group-size 3)
# gives one adapter for the three scenes.
#   tests/e2e_calibrate.sh BUILD_DIR
set -euo pipefail
source "$(dirname "$0")/e2e_lib.sh"
e2e_init "${1:-build}" e2e
"$fleetcal" synth --out "$work/segs" --segments 3 --frames 60 --size 96x72 --domain dusk --seed 5 >/dev/null

model=$(e2e_base_model)
cat > "$work/run.json" <<JSON
{"model": "$model", "calib_split": 30, "calib_images": 5, "threads": 1,
 "train": {"epochs": 2}, "eval": {"every": 3, "max_frames": 5}}
JSON

e2e_start_cluster

sleep 1
run=$("$fleetcal" submit "$work/segs/segments.txt" --config "$work/run.json" --tag e2e) || fail "submit"
st=$(e2e_wait_run "$run") || fail "run $run did not finish"
python3 - "$st" <<'PY' || fail "not every job succeeded"
import json, sys
s = json.loads(sys.argv[1])
bad = [j for j in s["jobs"] if j["state"] != "succeeded"]
assert not bad, bad
assert len(s["jobs"]) == 6, len(s["jobs"])
PY

scenes=$(grep -v '^#' "$work/segs/segments.txt" | cut -f1)
for scene in $scenes; do
  "$fleetcal" pull "$scene" -o "$work/pull/$scene" >/dev/null || fail "pull $scene"
  ls "$work/pull/$scene"/adapter.safetensors >/dev/null || fail "no adapter for $scene"
  n=$(sqlite3 "$work/db" "select count(distinct variant) from metrics where scene='$scene' and name='ate_m' and variant in ('pretrained','calibrated')")
  [[ $n == 2 ]] || fail "metrics of $scene: $n variants"
done

# Stored ATE == ATE recomputed from the stored trajectory and the ground truth.
for job in $(python3 -c 'import json,sys; print(" ".join(j["id"] for j in json.loads(sys.argv[1])["jobs"] if j["kind"]=="evaluate"))' "$st"); do
  "$fleetcal" artifacts "$job" -o "$work/art/$job" >/dev/null || fail "artifacts $job"
  recomputed=$("$fleetcal" ate "$work/art/$job/trajectory_calibrated.txt" "$work/art/$job/trajectory_gt.txt" --json)
  stored=$(sqlite3 "$work/db" "select value from metrics where job='$job' and variant='calibrated' and name='ate_m'")
  python3 -c 'import json,sys; a=json.loads(sys.argv[1])["ate_m"]; b=float(sys.argv[2]); assert abs(a-b) <= 1e-6+1e-5*abs(b), (a,b)' \
    "$recomputed" "$stored" || fail "ATE of $job: stored $stored, recomputed $recomputed"
  for f in calibrated.ply evaluate_diagnostics.json trajectory_pretrained.txt; do
    [[ -s $work/art/$job/$f ]] || fail "$job lacks $f"
  done
done

# Multi-scene concurrent calibration: one adapter for the group, an evaluate per scene.
grun=$("$fleetcal" submit "$work/segs/segments.txt" --config "$work/run.json" --group-size 3 --tag group) || fail "group submit"
gst=$(e2e_wait_run "$grun") || fail "group run did not finish"
python3 - "$gst" <<'PY' || fail "group run"
import json, sys
s = json.loads(sys.argv[1])
cal = [j for j in s["jobs"] if j["kind"] == "calibrate"]
ev = [j for j in s["jobs"] if j["kind"] == "evaluate"]
assert len(cal) == 1 and len(cal[0]["scenes"]) == 3, cal
assert len(ev) == 3 and all(j["state"] == "succeeded" for j in s["jobs"]), s["jobs"]
PY
for scene in $scenes; do
  "$fleetcal" pull "$scene" --run "$grun" -o "$work/gpull/$scene" >/dev/null || fail "group pull $scene"
done
# The same adapter for every scene of the group.
[[ $(sha256sum "$work"/gpull/*/adapter.safetensors | cut -d' ' -f1 | sort -u | wc -l) == 1 ]] || fail "group adapters differ"

"$fleetcal" store check --db "$work/db" >/dev/null || fail "store check"
echo "e2e ok: run $run and group run $grun"
