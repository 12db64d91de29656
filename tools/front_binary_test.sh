#!/usr/bin/env bash
# `fleetcal` (the front binary) links no libtorch; its help lists the torch
# subcommands too, and one of them runs through it in fleetcal-torch.
# Usage: front_binary_test.sh FLEETCAL [with-torch|without-torch]; a build
# without torch (FLEETCAL_WITH_TORCH=OFF) has the scheduler and client
# subcommands and no torch one.
set -euo pipefail
front=$1
mode=${2:-with-torch}
fail() { echo "FAIL: $*" >&2; exit 1; }
if ldd "$front" | grep -i torch; then fail "$front links libtorch"; fi
if [[ $mode == without-torch ]]; then
  help=$("$front" --help)
  for sub in scheduler submit status keygen store bench; do
    grep -qE "^  $sub( |$)" <<<"$help" || fail "fleetcal --help does not list $sub"
  done
  if grep -qE "^  (worker|demo|study)( |$)" <<<"$help"; then fail "a build without torch lists torch subcommands"; fi
  "$front" keygen --help >/dev/null || fail "keygen does not run"
  if "$front" worker --connect tcp://127.0.0.1:1 >/dev/null 2>&1; then fail "worker ran in a build without torch"; fi
  echo "ok (without torch)"
  exit 0
fi
torch_libs=$(ldd "$(dirname "$front")/fleetcal-torch")
grep -qi torch <<<"$torch_libs" || fail "fleetcal-torch links no libtorch (is ldd lying?)"
help=$("$front" --help)
for sub in scheduler submit status worker demo study infer bench; do
  grep -qE "^  $sub( |$)" <<<"$help" || fail "fleetcal --help does not list $sub"
done
bench_help=$("$front" bench --help)
for sub in scheduler memory model align; do
  grep -qE "^  $sub( |$)" <<<"$bench_help" || fail "fleetcal bench --help does not list $sub"
done
# A torch subcommand's own options come from fleetcal-torch.
worker_help=$("$front" worker --help)
grep -q -- "--connect" <<<"$worker_help" || fail "fleetcal worker --help is not the worker's"
# A torch subcommand through the front: ate runs in fleetcal-torch and its
# bad input is reported by it (exit 2, the file named).
set +e
out=$("$front" ate /nonexistent/est.txt /nonexistent/ref.txt 2>&1)
rc=$?
set -e
[[ $rc -eq 2 ]] || fail "ate on missing files exited $rc: $out"
grep -q "nonexistent" <<<"$out" || fail "ate's error does not name the file: $out"
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
printf '%s\n' "0 0 0 0 0 0 0 1" "1 1 0 0 0 0 0 1" "2 2 1 0 0 0 0 1" "3 3 1 1 0 0 0 1" >"$tmp/gt.txt"
"$front" ate "$tmp/gt.txt" "$tmp/gt.txt" --json >"$tmp/ate.json"
grep -q '"poses":4' "$tmp/ate.json" || fail "ate through the front printed $(cat "$tmp/ate.json")"
# Without fleetcal-torch beside it, a torch subcommand says what is missing.
cp "$front" "$tmp/fleetcal"
set +e
out=$("$tmp/fleetcal" worker --connect tcp://127.0.0.1:1 2>&1)
rc=$?
set -e
[[ $rc -eq 1 ]] || fail "a torch subcommand without fleetcal-torch exited $rc"
grep -q "fleetcal-torch" <<<"$out" || fail "the error does not name fleetcal-torch: $out"
"$tmp/fleetcal" keygen --help >/dev/null || fail "a client subcommand needs fleetcal-torch"
echo "ok"
