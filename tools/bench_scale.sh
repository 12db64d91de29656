#!/usr/bin/env bash
# A run of N segments (each line pointing at one folder) submitted to a
# scheduler on loopback with no workers: prints submit seconds, scheduler RSS
# after submit, and the latency of /metrics, /, the run page (its first page,
# a state filter, a late page) and `fleetcal status` (process start
# included) with the run queued.
#
#   tools/bench_scale.sh FLEETCAL [SEGMENTS]
set -euo pipefail
fleetcal=$1 n=${2:-10000}
tmp=$(mktemp -d)
free_port() { python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])'; }
port=$(free_port) http=$(free_port)
endpoint=tcp://127.0.0.1:$port
"$fleetcal" scheduler --db "$tmp/fleetcal.db" --bind "$endpoint" --http "127.0.0.1:$http" --log-level warn &
sched=$!
trap 'kill $sched 2>/dev/null; wait $sched 2>/dev/null; rm -rf "$tmp"' EXIT
mkdir "$tmp/segment"
for i in $(seq "$n"); do printf 'scene-%06d\t%s\n' "$i" "$tmp/segment"; done >"$tmp/list.txt"
for _ in $(seq 50); do "$fleetcal" status --connect "$endpoint" >/dev/null 2>&1 && break; sleep 0.1; done
rss_mb() { awk '/VmRSS/ {printf "%.0f", $2 / 1024}' "/proc/$sched/status"; }
rss0=$(rss_mb)
t0=$(date +%s%N)
run=$("$fleetcal" submit "$tmp/list.txt" --connect "$endpoint")
t1=$(date +%s%N)
sleep 1
ms() {  # milliseconds of a command, best of 3
  local best=999999 t0 t1 d
  for _ in 1 2 3; do
    t0=$(date +%s%N); "$@" >/dev/null 2>&1 || true; t1=$(date +%s%N)
    d=$(((t1 - t0) / 1000000)); ((d < best)) && best=$d
  done
  echo "$best"
}
# The request alone, as a scraper or a browser with a connection sees it
# (curl's time_total, best of 3): without curl's own start.
served_ms() {
  local best=999999999 t
  for _ in 1 2 3; do
    t=$(curl -sf -o /dev/null -w '%{time_total}' "$1" | awk '{printf "%d", $1 * 1000000}')
    ((t < best)) && best=$t
  done
  awk -v us="$best" 'BEGIN {printf "%.1f", us / 1000}'
}
echo "segments $n: submit $(((t1 - t0) / 1000000)) ms, scheduler RSS ${rss0} MB before and $(rss_mb) MB after"
echo "  /metrics $(ms curl -sf "http://127.0.0.1:$http/metrics") ms, / $(ms curl -sf "http://127.0.0.1:$http/") ms, /runs/RUN $(ms curl -sf "http://127.0.0.1:$http/runs/$run") ms (curl's start included)"
echo "  served in: /metrics $(served_ms "http://127.0.0.1:$http/metrics") ms, / $(served_ms "http://127.0.0.1:$http/") ms, /runs/RUN $(served_ms "http://127.0.0.1:$http/runs/$run") ms, /runs/RUN?state=failed $(served_ms "http://127.0.0.1:$http/runs/$run?state=failed") ms, /runs/RUN?page=1000 $(served_ms "http://127.0.0.1:$http/runs/$run?page=1000") ms"
echo "  fleetcal status $(ms "$fleetcal" status --connect "$endpoint") ms, status RUN $(ms "$fleetcal" status "$run" --connect "$endpoint") ms, status RUN --json $(ms "$fleetcal" status "$run" --json --connect "$endpoint") ms"
