#!/usr/bin/env bash
# The scheduler's memory stays bounded while many results with large
# adapters finish at once: 40 results x 8 MB (320 MB of uploads), 2 uploads
# holding credit at a time. Chunks are spooled to disk, so the scheduler's
# peak RSS may grow by the chunks in flight, not by the uploads: the credit
# window (2 uploads x 4 chunks x 256 KiB = 2 MiB), each chunk held twice at
# most (libzmq's message and the frame the codec copies it into), plus 16 MB
# for the rest of the run (the store's page cache, 2 MiB a connection; the
# jobs' records and messages): about 4 MB measured in all. Holding the
# uploads in memory would add >= 320 MB; credit to all 40 uploads at once
# 28 MB (measured; up to 80). Under AddressSanitizer (ctest sets
# ASAN_OPTIONS=quarantine_size_mb) freed chunks stay resident in its
# quarantine: that and as much again for their shadow, redzones and the
# sanitizer allocator's caches are added.
set -euo pipefail
fleetcal=$1/fleetcal
out=$("$fleetcal" bench memory --jobs 40 --mb 8 --workers 4 --max-uploads 2 --json)
echo "$out"
python3 - "$out" <<'PY'
import json, os, re, sys
r = json.loads(sys.argv[1])
assert r["succeeded"] == r["jobs"], f"only {r['succeeded']} of {r['jobs']} succeeded"
growth = r["scheduler_peak_rss_mb"] - r["scheduler_idle_rss_mb"]
rest_of_run_mb = 16
ceiling = 2 * r["credit_window_mb"] + rest_of_run_mb
quarantine = re.search(r"quarantine_size_mb=(\d+)", os.environ.get("ASAN_OPTIONS", ""))
if quarantine:
    ceiling += 2 * int(quarantine.group(1))
print(f"scheduler RSS grew by {growth:.1f} MB while {r['uploaded_mb']:.0f} MB were uploaded "
      f"(ceiling {ceiling:.0f} MB, with twice the {r['credit_window_mb']:.0f} MB credit window)")
assert growth < ceiling, "the scheduler's memory grew past its chunks in flight"
PY
