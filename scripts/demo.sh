#!/usr/bin/env bash
# Set up, build, and run `fleetcal demo`.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec build/fleetcal demo "$@"
