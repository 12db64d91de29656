#!/usr/bin/env bash
# Process start and one STATUS round trip of `fleetcal status` against a
# scheduler with an empty store, for two binaries in turn (e.g. a build of
# the one-binary fleetcal and of the torch-free front), alternating so both
# see the same machine load. Prints the mean of each and their ratio.
#
#   tools/bench_cli_start.sh BASELINE_FLEETCAL CANDIDATE_FLEETCAL [ROUNDS]
set -euo pipefail
base=$1 cand=$2 rounds=${3:-20}
tmp=$(mktemp -d)
port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')
"$cand" scheduler --db "$tmp/fleetcal.db" --bind "tcp://127.0.0.1:$port" --log-level warn &
sched=$!
trap 'kill $sched 2>/dev/null; wait $sched 2>/dev/null; rm -rf "$tmp"' EXIT
for _ in $(seq 50); do
  "$cand" status --connect "tcp://127.0.0.1:$port" >/dev/null 2>&1 && break
  sleep 0.1
done
one() {  # milliseconds of one `status`
  local t0 t1
  t0=$(date +%s%N)
  "$1" status --connect "tcp://127.0.0.1:$port" >/dev/null
  t1=$(date +%s%N)
  echo $(((t1 - t0) / 1000))
}
sum_b=0 sum_c=0
for _ in $(seq "$rounds"); do
  sum_b=$((sum_b + $(one "$base")))
  sum_c=$((sum_c + $(one "$cand")))
done
python3 - "$sum_b" "$sum_c" "$rounds" <<'PY'
import sys
b, c, n = int(sys.argv[1]) / 1000, int(sys.argv[2]) / 1000, int(sys.argv[3])
print(f"status start+reply, mean of {n}: baseline {b/n:.1f} ms, candidate {c/n:.1f} ms, "
      f"candidate/baseline {c/b:.3f}")
PY
