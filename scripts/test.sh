#!/usr/bin/env bash
# Set up, build, and run the whole test suite (unit, integration, end to end).
set -euo pipefail
cd "$(dirname "$0")/.."
start=$(date +%s)
bash scripts/setup.sh
built=$(date +%s)
cd build
rc=0
ctest --output-on-failure -j "${FLEETCAL_TEST_JOBS:-2}" --timeout 900 -LE gpu "$@" || rc=$?
# A short real fuzzing pass of every harness (the long runs: scripts/fuzz.sh).
cd ..
if [[ ${FLEETCAL_SKIP_FUZZ:-0} != 1 ]]; then
  bash scripts/fuzz.sh "${FLEETCAL_FUZZ_RUNS:-20000}" || rc=1
fi
echo "test.sh: build $((built - start)) s, tests $(( $(date +%s) - built )) s"
exit $rc
