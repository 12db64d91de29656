#!/usr/bin/env bash
# Installs the units with install-systemd.sh into a scratch DESTDIR and checks
# the result: every unit and sample is in place, what was asked for is
# enabled, local settings survive a second install, and the installed units
# pass check_units.sh.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
dest=$(mktemp -d)
trap 'rm -rf "$dest"' EXIT
DESTDIR=$dest bash "$here/../install-systemd.sh" --scheduler --gpus 2 --nightly
fail=0
for f in etc/systemd/system/fleetcal-scheduler.service 'etc/systemd/system/fleetcal-worker@.service' \
         etc/systemd/system/fleetcal-nightly.service etc/systemd/system/fleetcal-nightly.timer \
         etc/fleetcal/fleetcal.env etc/fleetcal/suite.txt; do
  [[ -f $dest/$f ]] || { echo "FAIL not installed: $f"; fail=1; }
done
expected=$'fleetcal-scheduler.service\nfleetcal-worker@0.service\nfleetcal-worker@1.service\nfleetcal-nightly.timer'
if [[ $(cat "$dest/etc/fleetcal/.enabled-units") != "$expected" ]]; then
  echo "FAIL enabled: $(tr '\n' ' ' <"$dest/etc/fleetcal/.enabled-units")"; fail=1
fi
echo "FLEETCAL_WORKER_SLOTS=2" >"$dest/etc/fleetcal/fleetcal.env"
DESTDIR=$dest bash "$here/../install-systemd.sh" >/dev/null
if [[ $(cat "$dest/etc/fleetcal/fleetcal.env") != "FLEETCAL_WORKER_SLOTS=2" ]]; then
  echo "FAIL a reinstall overwrote /etc/fleetcal/fleetcal.env"; fail=1
fi
if DESTDIR=$dest bash "$here/../install-systemd.sh" --gpus two >/dev/null 2>&1; then
  echo "FAIL --gpus two was accepted"; fail=1
fi
bash "$here/check_units.sh" "$dest/etc/systemd/system" fleetcal-scheduler.service \
  fleetcal-worker@1.service fleetcal-nightly.timer || fail=1
((fail == 0)) && echo "ok   install-systemd.sh"
exit $fail
