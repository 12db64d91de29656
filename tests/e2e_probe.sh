#!/usr/bin/env bash
# `fleetcal probe` end to end on two synthetic day segments and the base model:
#   - --ate --oracle aligns the ground truth's point maps: the pair graph and
#     the aligner then recover the test frames' trajectory (ATE near 0), which
#     is what makes the model's own ATE a measure of the model;
#   - --ate with the model's maps recovers motion (ratio under 1) but not
#     exactly (above the oracle's);
#   - --pairs prints a row per gap with the motion-blind error and the
#     motion-length figures, and the partner spread between the smallest and
#     largest gap;
#   - --oracle on a segment list without ground truth, and a --first-frame past
#     a segment's end, are refused, naming the segment.
#   tests/e2e_probe.sh BUILD_DIR
set -euo pipefail
source "$(dirname "$0")/e2e_lib.sh"
e2e_init "${1:-build}" e2e-probe

model=$(e2e_base_model)
"$fleetcal" synth --out "$work/data" --segments 2 --frames 60 --size 128x96 --domain day --seed 21 \
  > "$work/synth.log" 2>&1 || fail "synth"
echo '{"pair_graph": "seq-2", "calib_sampling": "even", "calib_split": 20, "eval": {"every": 4}}' > "$work/run.json"
probe() {  # NAME ARGS...
  local name=$1
  shift
  "$fleetcal" probe --model "$model" --config "$work/run.json" --threads 2 --json "$@" \
    > "$work/$name.json" 2> "$work/$name.log" || fail "probe $name"
}
probe oracle --ate "$work/data/segments.txt" --oracle
probe model --ate "$work/data/segments.txt" --pairs "$work/data/segments.txt" --gaps 1,10,20 --pairs-per-gap 4 --order time
python3 - "$work/oracle.json" "$work/model.json" <<'PY' || fail "probe figures"
import json, math, sys
oracle, model = (json.load(open(p)) for p in sys.argv[1:3])
assert oracle["oracle"] is True and model["oracle"] is False
assert len(oracle["trajectories"]) == 2, oracle
for t in oracle["trajectories"]:
    assert t["collapsed_m"] > 1, t
    assert t["ratio"] < 0.01, f"the ground truth's maps leave ATE {t['ate_m']} m: {t}"
    # The ground truth's maps put each camera at its true distance, in every
    # pair (before the alignment) and after it.
    assert t["step_err"] < 0.01, t
    assert sorted(t["pair_step_err"]) == ["1", "2"], t
    assert all(e < 1e-3 for e in t["pair_step_err"].values()), t
for t, o in zip(model["trajectories"], oracle["trajectories"]):
    assert t["scene"] == o["scene"]
    assert o["ate_m"] < t["ate_m"] < t["collapsed_m"], (t, o)
    assert all(e > o["pair_step_err"][g] for g, e in t["pair_step_err"].items()), (t, o)
rows = model["pairs"]
assert [r["gap"] for r in rows] == [1, 10, 20], rows
for r in rows:
    assert r["pairs"] > 0 and math.isfinite(r["view2"]) and r["view2_no_motion"] > 0, r
    # How far off each pair's motion length is, beside the typical-length guess's.
    assert math.isfinite(r["motion_length_err"]) and r["motion_length_guess_err"] >= 0, r
    assert -1 <= r["motion_length_corr"] <= 1, r
# The motion-blind error grows with the gap: the camera moves away from view 1.
assert rows[0]["view2_no_motion"] < rows[-1]["view2_no_motion"], rows
s = model["partner_spread"]
assert (s["near_gap"], s["far_gap"]) == (1, 20) and s["spread"] > 0 and s["view1_error"] > 0, s
PY

# A frame window past a segment's end is refused, naming the segment.
if "$fleetcal" probe --model "$model" --pairs "$work/data/segments.txt" --first-frame 59 --gaps 1 \
  > "$work/window.out" 2> "$work/window.log"; then
  fail "--first-frame past the end succeeded"
fi
grep -q "day-21-000" "$work/window.log" || fail "the window refusal does not name the segment"

# Segments without ground-truth depth: --oracle names the segment it cannot use.
mkdir -p "$work/nodepth"
cp -r "$work/data/day-21-000" "$work/nodepth/seg"
rm -rf "$work/nodepth/seg/depth"
printf 'seg\t%s\n' "$work/nodepth/seg" > "$work/nodepth/segments.txt"
if "$fleetcal" probe --model "$model" --config "$work/run.json" --ate "$work/nodepth/segments.txt" --oracle \
  > "$work/nodepth.out" 2> "$work/nodepth.log"; then
  fail "--oracle without ground-truth depth succeeded"
fi
grep -q "nodepth/seg" "$work/nodepth.log" || fail "the refusal does not name the segment"
echo "e2e_probe passed"
