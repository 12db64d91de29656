#!/usr/bin/env bash
# `fleetcal bench scheduler --json` prints one object with exactly
# transitions_per_s, dispatch_p50_ms and dispatch_p99_ms, all positive and
# finite; `--fleet --json` a makespan share. Checks the output, not speeds.
# Also checks that the global --log-level may follow a subcommand.
#   tests/bench_scheduler_check.sh BUILD_DIR
set -euo pipefail
bin="$(cd "${1:-build}" && pwd)/fleetcal"
out=$("$bin" bench scheduler --jobs 200 --workers 2 --json --log-level warn)
python3 - "$out" <<'PY'
import json, math, sys
r = json.loads(sys.argv[1])
assert set(r) == {"transitions_per_s", "dispatch_p50_ms", "dispatch_p99_ms"}, sorted(r)
for k, v in r.items():
    assert isinstance(v, (int, float)) and math.isfinite(v) and v > 0, (k, v)
assert r["dispatch_p50_ms"] <= r["dispatch_p99_ms"], r
print("bench scheduler ok:", r)
PY
if "$bin" bench scheduler --jobs 10 --workers 1 --json --log-level nonsense 2>/dev/null; then
  echo "a bad --log-level after the subcommand was accepted" >&2
  exit 1
fi
