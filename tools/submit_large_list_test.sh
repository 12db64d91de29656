#!/usr/bin/env bash
# `fleetcal submit` of a list too large for one message (20,001 segments,
# sent in parts) against a scheduler on loopback: one run with every job; a
# bad line anywhere refuses the run naming the line, and queues nothing.
set -euo pipefail
fleetcal=$1
fail() { echo "FAIL: $*" >&2; exit 1; }
tmp=$(mktemp -d)
port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')
endpoint=tcp://127.0.0.1:$port
"$fleetcal" scheduler --db "$tmp/fleetcal.db" --bind "$endpoint" --log-level warn &
sched=$!
trap 'kill $sched 2>/dev/null; wait $sched 2>/dev/null; rm -rf "$tmp"' EXIT
segment=$tmp/archive/2026/fleet-segments/drive-0001  # as long as an archive's paths
mkdir -p "$segment"
for i in $(seq 20001); do printf 'scene-%05d\t%s\n' "$i" "$segment"; done >"$tmp/list.txt"
(($(stat -c %s "$tmp/list.txt") > 1048576)) || fail "the list fits one message"
runs() { "$fleetcal" status --json --connect "$endpoint" | python3 -c 'import json,sys; print(len(json.load(sys.stdin)["runs"]))'; }
for _ in $(seq 50); do runs >/dev/null 2>&1 && break; sleep 0.1; done

# A bad line near the end: refused, naming it; nothing queued.
sed '19999s|.*|scene-bad\t/nonexistent/segment|' "$tmp/list.txt" >"$tmp/bad.txt"
set +e
out=$("$fleetcal" submit "$tmp/bad.txt" --connect "$endpoint" 2>&1)
rc=$?
set -e
[[ $rc -eq 2 ]] || fail "a bad line exited $rc: $out"
grep -q "line 19999" <<<"$out" || fail "the error does not name line 19999: $out"
[[ $(runs) -eq 0 ]] || fail "a refused list queued a run"

reply=$("$fleetcal" submit "$tmp/list.txt" --json --idempotency-key large-list-1 --connect "$endpoint")
python3 - "$reply" <<'PY' || fail "submit replied $reply"
import json, sys
r = json.loads(sys.argv[1])
assert r["jobs_total"] == 40002, r  # calibrate + evaluate per segment
PY
# The same command again (a resend): the same run, nothing queued twice.
again=$("$fleetcal" submit "$tmp/list.txt" --json --idempotency-key large-list-1 --connect "$endpoint")
grep -q '"repeated":true' <<<"$again" || fail "a repeat was not recognised: $again"
[[ $(runs) -eq 1 ]] || fail "expected one run"
"$fleetcal" status --json --connect "$endpoint" | python3 -c '
import json, sys
run = json.load(sys.stdin)["runs"][0]
assert run["jobs_total"] == 40002, run
assert run["counts"]["queued"] == 20001 and run["counts"]["pending"] == 20001, run
' || fail "the run does not hold every job"
echo ok
