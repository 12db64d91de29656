#!/usr/bin/env bash
# `fleetcal study` end to end on a small scale: two synthetic dusk
# segments, each calibrated by the product handlers with pseudo-labels chosen
# by calibrated confidence, for the ablation by raw confidence and, for the
# upper bound, labelled with the segment's ground truth at the selected
# pixels, then evaluated. Checks what the science figures rest on:
#   - every segment has all three variants, with finite metrics;
#   - the variants reuse the pretrained evaluation (the same pretrained
#     numbers in each: cached per scene, model and config);
#   - the summary's aggregate (share of segments with a lower ATE, median ATE
#     and AFE change) is what the per-segment numbers give;
#   - a rerun over the same folder resumes: finished segments are not redone.
#   tests/e2e_study.sh BUILD_DIR
set -euo pipefail
source "$(dirname "$0")/e2e_lib.sh"
e2e_init "${1:-build}" e2e-study

model=$(e2e_base_model)
cat > "$work/run.json" <<JSON
{"model": "$model", "calib_split": 100, "calib_images": 4, "threads": 1, "device": "cpu",
 "align": {"conf_transform": "none"}, "pseudo": {"keep_fraction": 0.3}, "train": {"epochs": 2},
 "eval": {"every": 1, "max_frames": 5}}
JSON
study() {  # LOG -> runs the study over $work/study
  "$fleetcal" study --out "$work/study" --segments 2 --frames 40 --size 128x96 --config "$work/run.json" \
    --ablation --upper-bound --threads 2 --json "$work/summary.json" > "$work/$1.out" 2> "$work/$1.log"
}
study first || fail "the study failed"
ls "$work"/study/results/*.json > /dev/null || fail "no per-segment results"
stamp_before=$(stat -c '%n %i %.9Y' "$work"/study/results/*.json | sort | tr '\n' ' ')

python3 - "$work/summary.json" <<'PY' || fail "the summary does not match its segments"
import json, math, statistics, sys
s = json.load(open(sys.argv[1]))
segs = s["segments"]
assert len(segs) == 2, f"{len(segs)} segments in the summary"
agg = s["aggregate"]
for variant in ("calibrated", "raw", "gt"):
    ev = [seg[variant]["evaluate"] for seg in segs]
    for e in ev:
        for k in ("pretrained/ate_m", "calibrated/ate_m", "pretrained/afe_pct", "calibrated/afe_pct"):
            assert isinstance(e.get(k), (int, float)) and math.isfinite(e[k]), f"{variant}: {k} = {e.get(k)}"
    pre = [e["pretrained/ate_m"] for e in ev]
    cal = [e["calibrated/ate_m"] for e in ev]
    a = agg[variant]
    assert a["segments"] == 2, a
    assert a["ate_lower"] == sum(c < p for c, p in zip(cal, pre)), (a, pre, cal)
    want = statistics.median([100 * (c - p) / p for c, p in zip(cal, pre)])
    assert abs(a["median_ate_change_pct"] - want) < 1e-9, (a["median_ate_change_pct"], want)
    want = statistics.median([e["calibrated/afe_pct"] - e["pretrained/afe_pct"] for e in ev])
    assert abs(a["median_afe_change_pts"] - want) < 1e-9, (a["median_afe_change_pts"], want)
# The other variants' pretrained side is the main variant's, not a second evaluation.
for seg in segs:
    m = seg["calibrated"]["evaluate"]
    for other in ("raw", "gt"):
        r = seg[other]["evaluate"]
        for k in ("pretrained/ate_m", "pretrained/afe_pct"):
            assert m[k] == r[k], f"pretrained {k} differs between calibrated and {other}: {m[k]} vs {r[k]}"
# The upper bound trains on other labels than the method: its adapter differs.
for seg in segs:
    assert seg["gt"]["evaluate"]["calibrated/ate_m"] != seg["calibrated"]["evaluate"]["calibrated/ate_m"] or \
        seg["gt"]["evaluate"]["calibrated/afe_pct"] != seg["calibrated"]["evaluate"]["calibrated/afe_pct"], \
        "the GT-labelled adapter evaluates exactly as the method's"
PY
grep -q "ATE lower on" "$work/first.out" || fail "no summary line printed"

# Resume: the second run finds every segment finished and rewrites nothing.
study second || fail "the rerun failed"
stamp_after=$(stat -c '%n %i %.9Y' "$work"/study/results/*.json | sort | tr '\n' ' ')
[[ $stamp_before == "$stamp_after" ]] || fail "the rerun redid finished segments"
cmp -s <(grep "ATE lower on" "$work/first.out") <(grep "ATE lower on" "$work/second.out") ||
  fail "the rerun's summary differs"
echo "e2e_study: ok"
