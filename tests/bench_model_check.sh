#!/usr/bin/env bash
# `fleetcal bench model --json` gives forward time per pair and LoRA
# training-step time for config A and for the shipped tiny model (when the
# weights are there), on CPU with 1 and 2 threads. Checks the rows, not speeds.
#   tests/bench_model_check.sh BUILD_DIR
set -euo pipefail
tiny=$(ls "$(dirname "$0")"/../jobs/model/weights/*.safetensors 2>/dev/null | head -1 || true)
out=$("$(cd "${1:-build}" && pwd)/fleetcal" bench model --iters 1 --json ${tiny:+--tiny "$tiny"})
python3 - "$out" "${tiny:+1}" <<'PY'
import json, sys
rows = json.loads(sys.argv[1])
want = {("config-A", 1), ("config-A", 2)}
if sys.argv[2]:
    want |= {("tiny", 1), ("tiny", 2)}
got = set()
for r in rows:
    assert r["device"] == "cpu", r
    assert r["forward_ms_per_pair"] > 0 and r["lora_step_ms_batch2"] > 0, r
    got.add((r["model"].split(" ")[0], r["threads"]))
assert got == want, (got, want)
print("bench model ok:", sorted(got))
PY
