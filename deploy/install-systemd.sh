#!/usr/bin/env bash
# Installs fleetcal's systemd units on this host (as root): the fleetcal user,
# the binary, the units, /etc/fleetcal/{fleetcal.env,suite.txt} (kept when
# they exist), then enables what was asked for.
#
#   deploy/install-systemd.sh --binary build/fleetcal --scheduler --gpus 4 --nightly
#
# DESTDIR=DIR installs into DIR instead of / (packaging, tests); SYSTEMCTL and
# USERADD replace those commands (e.g. SYSTEMCTL=true to skip enabling).
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
destdir=${DESTDIR:-}
systemctl=${SYSTEMCTL:-systemctl}
useradd=${USERADD:-useradd}
binary="" scheduler=0 gpus=0 nightly=0

usage() { sed -n '2,10s/^# \{0,1\}//p' "$0"; exit 2; }
while (($#)); do
  case $1 in
    --binary) binary=${2:?--binary needs a path}; shift 2 ;;
    --scheduler) scheduler=1; shift ;;
    --gpus) gpus=${2:?--gpus needs a count}; shift 2 ;;
    --nightly) nightly=1; shift ;;
    -h | --help) usage ;;
    *) echo "install-systemd: unknown argument $1" >&2; usage ;;
  esac
done
if ! [[ $gpus =~ ^[0-9]+$ ]]; then echo "install-systemd: --gpus wants a number" >&2; exit 2; fi
if [[ -z $destdir && $(id -u) -ne 0 ]]; then
  echo "install-systemd: run as root (or set DESTDIR)" >&2; exit 2
fi

if [[ -z $destdir ]] && ! id fleetcal >/dev/null 2>&1; then
  "$useradd" --system --home-dir /var/lib/fleetcal --no-create-home \
    --shell /usr/sbin/nologin fleetcal
fi
install -d "$destdir/etc/systemd/system" "$destdir/etc/fleetcal" "$destdir/usr/local/bin"
if [[ -n $binary ]]; then
  install -m 0755 "$binary" "$destdir/usr/local/bin/fleetcal"
  # The torch subcommands (worker, nightly, ...) run in fleetcal-torch beside it.
  torch_binary=$(dirname "$binary")/fleetcal-torch
  if [[ -x $torch_binary ]]; then install -m 0755 "$torch_binary" "$destdir/usr/local/bin/fleetcal-torch"; fi
fi
for unit in "$here"/systemd/*.service "$here"/systemd/*.timer; do
  install -m 0644 "$unit" "$destdir/etc/systemd/system/"
done
# Local settings survive a reinstall.
for sample in fleetcal.env suite.txt; do
  if [[ ! -e $destdir/etc/fleetcal/$sample ]]; then
    install -m 0640 "$here/config/$sample" "$destdir/etc/fleetcal/$sample"
  fi
done
if [[ -z $destdir ]]; then chgrp fleetcal /etc/fleetcal/fleetcal.env; fi

units=()
((scheduler)) && units+=(fleetcal-scheduler.service)
for ((gpu = 0; gpu < gpus; gpu++)); do units+=("fleetcal-worker@${gpu}.service"); done
((nightly)) && units+=(fleetcal-nightly.timer)
if [[ -z $destdir ]]; then "$systemctl" daemon-reload; fi
if ((${#units[@]})); then
  if [[ -n $destdir ]]; then
    printf '%s\n' "${units[@]}" >"$destdir/etc/fleetcal/.enabled-units"
  else
    "$systemctl" enable --now "${units[@]}"
  fi
fi
echo "install-systemd: installed units; enabled: ${units[*]:-none}"
