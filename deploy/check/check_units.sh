#!/usr/bin/env bash
# Checks systemd units with `systemd-analyze verify`, run against a scratch
# root that holds the system's own units, ours, and a stand-in for
# /usr/local/bin/fleetcal (verify insists that ExecStart's binary exists).
# systemd-analyze exits 0 on unknown keys and unparsable values, printing a
# warning only, so any output that names one of our units is a failure too.
# Where systemd-analyze cannot run (no systemd package, a container without
# what it needs), the unit parser check_units.py still runs and says so.
#
# usage: check_units.sh UNIT_DIR UNIT...   e.g. fleetcal-worker@0.service
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
dir=$(cd "$1" && pwd)
shift

# The parser's checks (known keys, fleetcal command lines) run everywhere.
python3 "$here/check_units.py" "$dir"

sys_units=""
for d in /usr/lib/systemd/system /lib/systemd/system; do
  if [[ -d $d ]]; then sys_units=$d; break; fi
done
if ! command -v systemd-analyze >/dev/null || [[ -z $sys_units ]]; then
  echo "check_units: systemd-analyze or the system units are missing;" \
       "only the parser check ran (install the systemd package for the full check)"
  exit 0
fi

root=$(mktemp -d)
trap 'rm -rf "$root"' EXIT
mkdir -p "$root/etc/systemd/system" "$root/usr/lib/systemd" "$root/usr/local/bin"
cp -a "$sys_units" "$root/usr/lib/systemd/system"
printf '#!/bin/sh\nexit 0\n' >"$root/usr/local/bin/fleetcal"
chmod 755 "$root/usr/local/bin/fleetcal"

# Can verify run here at all? A trivial unit must pass.
cat >"$root/etc/systemd/system/check-probe.service" <<'UNIT'
[Unit]
Description=probe
[Service]
Type=oneshot
ExecStart=/usr/local/bin/fleetcal --help
UNIT
if ! probe=$(systemd-analyze verify --man=no --root="$root" check-probe.service 2>&1) ||
   [[ -n $probe ]]; then
  echo "check_units: systemd-analyze verify cannot run here ($probe);" \
       "only the parser check ran"
  exit 0
fi

shopt -s nullglob
for f in "$dir"/*.service "$dir"/*.timer; do cp "$f" "$root/etc/systemd/system/"; done

fail=0
for unit in "$@"; do
  if ! out=$(systemd-analyze verify --man=no --root="$root" "$unit" 2>&1); then
    echo "FAIL $unit:"; echo "$out"; fail=1; continue
  fi
  base=${unit%%@*}
  base=${base%.*}
  if grep -F "$base" <<<"$out"; then
    echo "FAIL $unit: systemd-analyze warned (above)"; fail=1; continue
  fi
  echo "ok   $unit (systemd-analyze verify)"
done

for timer in "$dir"/*.timer; do
  while IFS= read -r spec; do
    if ! systemd-analyze calendar "$spec" >/dev/null 2>&1; then
      echo "FAIL $(basename "$timer"): OnCalendar=$spec does not parse"; fail=1
    else
      echo "ok   $(basename "$timer"): OnCalendar=$spec"
    fi
  done < <(sed -n 's/^OnCalendar=//p' "$timer")
done
exit $fail
