#!/usr/bin/env bash
# Issue 17: `fleetcal bench scale --json` prints one object with every figure
# of a queued run (submit, scheduler memory, pages, status, dispatch), each a
# sane value. A small run: this checks the output, not speeds.
#   tests/bench_scale_check.sh BUILD_DIR
set -euo pipefail
bin="$(cd "${1:-build}" && pwd)/fleetcal"
out=$("$bin" bench scale --segments 300 --jobs 40 --workers 2 --repeats 1 --json --log-level warn)
python3 - "$out" <<'PY'
import json, math, sys
r = json.loads(sys.argv[1])
figures = {"submit_s", "scheduler_rss_before_mb", "scheduler_rss_after_submit_mb",
           "scheduler_peak_rss_mb", "metrics_ms", "index_ms", "run_page_ms",
           "run_page_failed_ms", "run_page_late_ms", "status_ms", "status_run_ms",
           "status_run_json_ms", "empty_queue_transitions_per_s",
           "full_queue_transitions_per_s", "full_to_empty_queue_ratio"}
counts = {"segments", "queued_jobs", "dispatch_jobs"}
assert set(r) == figures | counts, sorted(set(r) ^ (figures | counts))
for k in figures:
    assert isinstance(r[k], (int, float)) and math.isfinite(r[k]) and r[k] > 0, (k, r[k])
assert r["segments"] == 300 and r["dispatch_jobs"] == 40, r
# One calibrate job per segment is queued (its evaluate job waits for it).
assert r["queued_jobs"] == 300, r
assert r["scheduler_peak_rss_mb"] >= r["scheduler_rss_after_submit_mb"], r
ratio = r["full_queue_transitions_per_s"] / r["empty_queue_transitions_per_s"]
assert abs(ratio - r["full_to_empty_queue_ratio"]) < 1e-9 * max(1, ratio), r
print("bench scale ok:", r)
PY
if "$bin" bench scale --segments 0 --json 2>/dev/null; then
  echo "bench scale accepted --segments 0" >&2
  exit 1
fi
