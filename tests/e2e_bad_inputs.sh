#!/usr/bin/env bash
# Bad inputs end to end on loopback: a scheduler and two worker
# processes run the real calibrate and evaluate jobs. A first run of a good
# segment succeeds; a second run holds segments with corrupt images, with
# truncated images, with a single frame, with images of two sizes, and the
# good one again. Checks: each bad segment's calibrate job fails at its first
# attempt (a permanent error naming the file or segment) and its evaluate job
# never runs; the good segment succeeds; both workers and the scheduler are
# still up and serve a third run; the first run's artifacts and metrics are
# unchanged; `fleetcal store check` passes.
#   tests/e2e_bad_inputs.sh BUILD_DIR
set -euo pipefail
source "$(dirname "$0")/e2e_lib.sh"
e2e_init "${1:-build}" e2e_bad
"$fleetcal" synth --out "$work/segs" --segments 5 --frames 40 --size 96x72 --domain dusk --seed 7 >/dev/null
"$fleetcal" synth --out "$work/small" --segments 1 --frames 8 --size 64x48 --domain dusk --seed 8 >/dev/null
mapfile -t rows < <(grep -v '^#' "$work/segs/segments.txt")
good=${rows[0]}
corrupt=${rows[1]}
truncated=${rows[2]}
few=${rows[3]}
mixed=${rows[4]}
model=$(e2e_base_model)
cat > "$work/run.json" <<JSON
{"model": "$model", "calib_split": 20, "calib_images": 4, "sample_seed": 1, "threads": 1,
 "train": {"epochs": 1}, "eval": {"every": 4, "max_frames": 4}}
JSON

e2e_start_cluster

snapshot() {  # what the first run stored
  sqlite3 "$work/db" "select a.job, a.name, a.sha256, a.bytes from artifacts a join jobs j on j.id = a.job where j.run = '$1' order by a.id;
                      select job, scene, variant, name, value from metrics where run = '$1' order by job, scene, variant, name;"
}

sleep 1
printf '%s\n' "$good" > "$work/good.txt"
run1=$("$fleetcal" submit "$work/good.txt" --config "$work/run.json" --tag first) || fail "submit 1"
st1=$(e2e_wait_run "$run1") || fail "run 1 did not finish"
python3 -c 'import json,sys; s=json.loads(sys.argv[1]); assert all(j["state"]=="succeeded" for j in s["jobs"]), s' "$st1" \
  || fail "the good segment did not calibrate"
before=$(snapshot "$run1")
[[ -n $before ]] || fail "run 1 stored nothing"

# Every calibration image of the sampled set is damaged: frames 0..19 are
# the calibration split, all of them.
cdir=$(cut -f2 <<<"$corrupt")
for f in "$cdir"/images/0000[01]?.png; do head -c 100 /dev/urandom > "$f"; done
tdir=$(cut -f2 <<<"$truncated")
for f in "$tdir"/images/0000[01]?.png; do truncate -s 200 "$f"; done
fdir=$(cut -f2 <<<"$few")  # one frame left
find "$fdir/images" "$fdir/depth" -name '*.png' ! -name 000000.png -delete
head -1 "$fdir/poses.txt" > "$fdir/poses.one" && mv "$fdir/poses.one" "$fdir/poses.txt"
mdir=$(cut -f2 <<<"$mixed")  # frame 5 at 64x48 among 96x72 ones
cp "$(grep -v '^#' "$work/small/segments.txt" | cut -f2)/images/000005.png" "$mdir/images/000005.png"
printf '%s\n' "$good" "$corrupt" "$truncated" "$few" "$mixed" > "$work/mixed.txt"
run2=$("$fleetcal" submit "$work/mixed.txt" --config "$work/run.json" --tag mixed) || fail "submit 2"
st2=$(e2e_wait_run "$run2") || fail "run 2 did not finish"
python3 - "$st2" "$(cut -f1 <<<"$good")" <<'PY' || fail "run 2: bad segments not failed as they should be"
import json, sys
s, good = json.loads(sys.argv[1]), sys.argv[2]
for j in s["jobs"]:
    scene = j["scenes"][0]
    if scene == good:
        assert j["state"] == "succeeded", j
    elif j["kind"] == "calibrate":
        # Permanent: failed at the first attempt, with a message naming the input.
        assert j["state"] == "failed" and j["attempt"] == 1, j
        assert j["error"] and scene in j["error"], j
    else:
        assert j["state"] in ("cancelled", "failed") and j["attempt"] == 0, j
assert s["state"] == "failed", s["state"]
PY
# Nobody crashed: both workers still registered, and they serve a third run.
"$fleetcal" status --json | python3 -c 'import json,sys; w=json.load(sys.stdin)["workers"]; assert len(w) == 2, w' \
  || fail "a worker is gone"
run3=$("$fleetcal" submit "$work/good.txt" --config "$work/run.json" --tag third) || fail "submit 3"
st3=$(e2e_wait_run "$run3") || fail "run 3 did not finish"
python3 -c 'import json,sys; s=json.loads(sys.argv[1]); assert s["state"]=="succeeded", s' "$st3" || fail "run 3"
# The first run's results are what they were.
[[ $(snapshot "$run1") == "$before" ]] || fail "run 1's stored results changed"
"$fleetcal" store check --db "$work/db" >/dev/null || fail "store check"
echo "e2e bad inputs ok: $run1, $run2 (4 bad segments failed permanently), $run3"
