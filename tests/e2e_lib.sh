# Shared by the end-to-end scripts (source it after `set -euo pipefail`):
#   e2e_init BUILD_DIR NAME   sets $fleetcal, $root, $work (a fresh folder, removed
#                             on exit unless KEEP=1), stops started processes on exit
#   fail MESSAGE              prints the logs under $work and exits 1
#   e2e_base_model            prints the base model: the shipped tiny model, else a
#                             minute of the project's own pretraining on a day segment
#   e2e_nightly_config MODEL EPOCHS LR LR_MIN
#                             prints the small nightly run config (20 calibration
#                             and 20 test frames of a 40-frame segment)
#   e2e_start_cluster         a scheduler and two CPU workers on a free loopback port;
#                             exports FLEETCAL_SCHEDULER
#   e2e_wait_run RUN          waits (up to 10 min) until no job of RUN is pending,
#                             queued or running; prints its final status JSON
pids=()
e2e_init() {
  fleetcal=$(cd "$1" && pwd)/fleetcal
  root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
  e2e_name=$2
  work=$(mktemp -d "/tmp/fleetcal-$2.XXXXXX")
  trap e2e_cleanup EXIT
  export FLEETCAL_CACHE_DIR=$work/cache
}
e2e_cleanup() {
  for p in "${pids[@]}"; do kill -TERM "$p" 2>/dev/null || true; done
  sleep 1
  for p in "${pids[@]}"; do kill -KILL "$p" 2>/dev/null || true; done
  if [[ ${KEEP:-0} != 1 ]]; then rm -rf "$work"; fi
}
fail() {
  echo "$e2e_name FAILED: $*" >&2
  for f in "$work"/*.log "$work"/*.out; do [[ -e $f ]] && { echo "--- $f"; tail -20 "$f"; }; done >&2
  exit 1
}
e2e_base_model() {
  local model
  model=$(ls "$root"/jobs/model/weights/*.safetensors 2>/dev/null | head -1 || true)
  if [[ -z $model ]]; then
    "$fleetcal" synth --out "$work/train" --segments 1 --frames 60 --size 64x48 --domain day --seed 9 >/dev/null
    "$fleetcal" pretrain --train "$work/train/segments.txt" --out "$work/mini" --steps 300 --batch 4 \
      --size 64x48 --enc 32/1/2 --dec 32/1/2 --threads 2 --eval-every 1000 > "$work/pretrain.log" 2>&1 \
      || fail "pretrain"
    model=$work/mini.safetensors
  fi
  echo "$model"
}
e2e_nightly_config() {
  cat <<JSON
{"model": "$1", "calib_split": 100, "calib_images": 4, "threads": 1, "device": "cpu",
 "align": {"conf_transform": "none"}, "pseudo": {"keep_fraction": 0.3},
 "train": {"epochs": $2, "lr": $3, "lr_min": $4},
 "eval": {"every": 1, "max_frames": 5}}
JSON
}
e2e_start_cluster() {
  local port w
  port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')
  ep=tcp://127.0.0.1:$port
  "$fleetcal" scheduler --db "$work/db" --bind "$ep" > "$work/scheduler.log" 2>&1 &
  pids+=($!)
  for w in 1 2; do
    "$fleetcal" worker --connect "$ep" --device cpu --slots 1 > "$work/worker$w.log" 2>&1 &
    pids+=($!)
  done
  export FLEETCAL_SCHEDULER=$ep
}
e2e_wait_run() {
  for _ in $(seq 1 600); do
    st=$("$fleetcal" status "$1" --json 2>/dev/null || true)
    if [[ -n $st ]] && python3 -c 'import json,sys; c=json.loads(sys.argv[1])["counts"]; sys.exit(0 if c["pending"]+c["queued"]+c["running"]==0 else 1)' "$st"; then
      echo "$st"; return 0
    fi
    sleep 1
  done
  return 1
}
