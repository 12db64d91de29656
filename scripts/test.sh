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
echo "test.sh: build $((built - start)) s, tests $(( $(date +%s) - built )) s"
exit $rc
