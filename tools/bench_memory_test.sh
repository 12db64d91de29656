#!/usr/bin/env bash
# The scheduler's memory stays bounded while many results with large
# adapters finish at once: 40 results x 8 MB (320 MB of uploads), 2 uploads
# holding credit at a time. Chunks are spooled to disk, so the scheduler's
# peak RSS may grow by the credit window and bookkeeping, not by the uploads;
# holding them in memory would add >= 320 MB.
set -euo pipefail
fleetcal=$1/fleetcal
out=$("$fleetcal" bench memory --jobs 40 --mb 8 --workers 4 --max-uploads 2 --json)
echo "$out"
python3 - "$out" <<'PY'
import json, sys
r = json.loads(sys.argv[1])
assert r["succeeded"] == r["jobs"], f"only {r['succeeded']} of {r['jobs']} succeeded"
growth = r["scheduler_peak_rss_mb"] - r["scheduler_idle_rss_mb"]
print(f"scheduler RSS grew by {growth:.1f} MB while {r['uploaded_mb']:.0f} MB were uploaded")
assert growth < 0.25 * r["uploaded_mb"], "the scheduler's memory grew with the uploads"
PY
