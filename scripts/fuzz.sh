#!/usr/bin/env bash
# Builds the libFuzzer harnesses with clang into build-fuzz/ and runs each.
#   scripts/fuzz.sh [RUNS] [NAME...]     RUNS: executions per harness (default 1000000)
# New interesting inputs are merged into fuzz/corpus/NAME (kept in git) unless
# FUZZ_MERGE=0 (the test suite's short pass: it leaves the source tree as it
# was); a crash leaves its input in build-fuzz/artifacts/ and the script exits 1.
set -euo pipefail
cd "$(dirname "$0")/.."
runs=${1:-1000000}
shift || true
command -v clang++-14 >/dev/null || { echo "fuzz.sh: needs clang-14 and libclang-rt-14-dev" >&2; exit 2; }
if [[ ! -f build-fuzz/build.ninja ]]; then
  CC=clang-14 CXX=clang++-14 cmake -S . -B build-fuzz -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
    -DFLEETCAL_FUZZ=ON >/dev/null
fi
cmake --build build-fuzz --target fuzzers -j "$(nproc)"
names=("$@")
if ((${#names[@]} == 0)); then
  for d in fuzz/corpus/*/; do names+=("$(basename "$d")"); done
fi
mkdir -p build-fuzz/artifacts
rc=0
for n in "${names[@]}"; do
  [[ -x build-fuzz/fuzz/$n ]] || { echo "fuzz.sh: no harness $n"; rc=1; continue; }
  work=build-fuzz/work/$n
  rm -rf "$work"; mkdir -p "$work"
  start=$(date +%s)
  if ! build-fuzz/fuzz/$n -runs="$runs" -max_len=65536 -artifact_prefix=build-fuzz/artifacts/$n- \
      -print_final_stats=1 "$work" "fuzz/corpus/$n" > "build-fuzz/$n.log" 2>&1; then
    echo "fuzz.sh: $n FAILED, see build-fuzz/$n.log"; rc=1; continue
  fi
  execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "build-fuzz/$n.log" | grep -o '[0-9]*$' || echo "?")
  # Keep a minimized set of what was found.
  if [[ ${FUZZ_MERGE:-1} != 0 ]]; then
    build-fuzz/fuzz/$n -merge=1 "fuzz/corpus/$n" "$work" >/dev/null 2>&1 || true
  fi
  echo "fuzz.sh: $n ok, $execs executions in $(( $(date +%s) - start )) s, corpus $(ls "fuzz/corpus/$n" | wc -l) files"
done
exit $rc
