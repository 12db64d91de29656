#!/usr/bin/env bash
# Set up, build, and run the whole test suite (unit, integration, end to end,
# a short real fuzzing pass of every harness).
set -euo pipefail
cd "$(dirname "$0")/.."
start=$(date +%s)
bash scripts/setup.sh
echo "test.sh: set-up and build took $(( $(date +%s) - start )) s"
cd build
exec ctest --output-on-failure -j "${FLEETCAL_TEST_JOBS:-2}" --timeout 900 -LE 'gpu|released' "$@"
