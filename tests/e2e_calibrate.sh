#!/usr/bin/env bash
# End to end on loopback: a scheduler, two worker processes, three
# synthetic segments, the real calibrate and evaluate jobs with a tiny model.
# Checks: every job succeeds; each scene has an adapter whose checksum verifies
# on pull; metrics of both variants are in the store; the stored ATE of each
# evaluate job equals the ATE recomputed from its stored trajectory and the
# ground truth; `fleetcal store check` passes; a group submit (--group-size 3)
# gives one adapter for the three scenes; `fleetcal export` of an evaluate job
# in COLMAP, PLY and TUM reads back consistent with the job's artifacts.
#   tests/e2e_calibrate.sh BUILD_DIR
set -euo pipefail
source "$(dirname "$0")/e2e_lib.sh"
e2e_init "${1:-build}" e2e
"$fleetcal" synth --out "$work/segs" --segments 3 --frames 60 --size 96x72 --domain dusk --seed 5 >/dev/null

model=$(e2e_base_model)
cat > "$work/run.json" <<JSON
{"model": "$model", "calib_split": 30, "calib_images": 5, "threads": 1,
 "train": {"epochs": 2}, "eval": {"every": 3, "max_frames": 5}}
JSON

e2e_start_cluster

sleep 1
run=$("$fleetcal" submit "$work/segs/segments.txt" --config "$work/run.json" --tag e2e) || fail "submit"
st=$(e2e_wait_run "$run") || fail "run $run did not finish"
python3 - "$st" <<'PY' || fail "not every job succeeded"
import json, sys
s = json.loads(sys.argv[1])
bad = [j for j in s["jobs"] if j["state"] != "succeeded"]
assert not bad, bad
assert len(s["jobs"]) == 6, len(s["jobs"])
PY

scenes=$(grep -v '^#' "$work/segs/segments.txt" | cut -f1)
for scene in $scenes; do
  "$fleetcal" pull "$scene" -o "$work/pull/$scene" >/dev/null || fail "pull $scene"
  ls "$work/pull/$scene"/adapter.safetensors >/dev/null || fail "no adapter for $scene"
  n=$(sqlite3 "$work/db" "select count(distinct variant) from metrics where scene='$scene' and name='ate_m' and variant in ('pretrained','calibrated')")
  [[ $n == 2 ]] || fail "metrics of $scene: $n variants"
done

# Stored ATE == ATE recomputed from the stored trajectory and the ground truth.
for job in $(python3 -c 'import json,sys; print(" ".join(j["id"] for j in json.loads(sys.argv[1])["jobs"] if j["kind"]=="evaluate"))' "$st"); do
  "$fleetcal" artifacts "$job" -o "$work/art/$job" >/dev/null || fail "artifacts $job"
  recomputed=$("$fleetcal" ate "$work/art/$job/trajectory_calibrated.txt" "$work/art/$job/trajectory_gt.txt" --json)
  stored=$(sqlite3 "$work/db" "select value from metrics where job='$job' and variant='calibrated' and name='ate_m'")
  python3 -c 'import json,sys; a=json.loads(sys.argv[1])["ate_m"]; b=float(sys.argv[2]); assert abs(a-b) <= 1e-6+1e-5*abs(b), (a,b)' \
    "$recomputed" "$stored" || fail "ATE of $job: stored $stored, recomputed $recomputed"
  for f in calibrated.ply evaluate_diagnostics.json trajectory_pretrained.txt; do
    [[ -s $work/art/$job/$f ]] || fail "$job lacks $f"
  done
done

# fleetcal export of an evaluate job, read back by a reader of this test's own:
# COLMAP camera centres (-R^T t of the world-to-camera quaternion, w first)
# equal the exported TUM trajectory within 1e-6 m, focals are the job's stored
# ones, points3D has the PLY's points; the PLY and TUM exports are the stored
# artifacts' bytes. A calibrate job and an unknown job are refused by name.
ejob=$(python3 -c 'import json,sys; print([j["id"] for j in json.loads(sys.argv[1])["jobs"] if j["kind"]=="evaluate"][0])' "$st")
cjob=$(python3 -c 'import json,sys; print([j["id"] for j in json.loads(sys.argv[1])["jobs"] if j["kind"]=="calibrate"][0])' "$st")
for f in colmap tum ply; do
  "$fleetcal" export "$ejob" --format $f -o "$work/export/$f" >/dev/null || fail "export $ejob --format $f"
done
cmp "$work/export/ply/calibrated.ply" "$work/art/$ejob/calibrated.ply" || fail "exported PLY differs from the artifact"
for t in calibrated pretrained gt; do
  cmp "$work/export/tum/trajectory_$t.txt" "$work/art/$ejob/trajectory_$t.txt" || fail "exported TUM $t differs"
done
python3 - "$work/export/colmap" "$work/export/tum/trajectory_calibrated.txt" "$work/art/$ejob/cameras_calibrated.json" \
  "$work/art/$ejob/calibrated.ply" <<'PY' || fail "COLMAP export of $ejob does not read back"
import json, math, sys
colmap, tum, stored, ply = sys.argv[1:]
def data(path):
    return [l.rstrip("\n") for l in open(path) if not l.startswith("#")]
cams = {}
for l in data(colmap + "/cameras.txt"):
    f = l.split()
    cams[int(f[0])] = (f[1], int(f[2]), int(f[3]), [float(x) for x in f[4:]])
lines = data(colmap + "/images.txt")
assert len(lines) % 2 == 0, len(lines)
images = []
for k in range(0, len(lines), 2):
    f = lines[k].split()
    qw, qx, qy, qz, tx, ty, tz = map(float, f[1:8])
    assert lines[k + 1] == "", "2D points line should be empty"
    images.append(((qw, qx, qy, qz), (tx, ty, tz), int(f[8]), f[9]))
traj = [list(map(float, l.split())) for l in data(tum) if l.strip()]
rec = json.load(open(stored))
assert len(images) == len(traj) == len(rec["views"]) >= 3, (len(images), len(traj), len(rec["views"]))
def rot(w, x, y, z):  # world-to-camera rotation of a unit quaternion, w first
    return [[1 - 2*(y*y + z*z), 2*(x*y - w*z), 2*(x*z + w*y)],
            [2*(x*y + w*z), 1 - 2*(x*x + z*z), 2*(y*z - w*x)],
            [2*(x*z - w*y), 2*(y*z + w*x), 1 - 2*(x*x + y*y)]]
for (q, t, cam, name), line, view in zip(images, traj, rec["views"]):
    assert abs(sum(c * c for c in q) - 1) < 1e-9 and q[0] >= 0, q
    R = rot(*q)
    centre = [-sum(R[r][c] * t[r] for r in range(3)) for c in range(3)]
    err = math.dist(centre, line[1:4])
    assert err <= 1e-6, (name, centre, line[1:4], err)
    model, w, h, params = cams[cam]
    assert model == "PINHOLE" and (w, h) == (rec["width"], rec["height"]), (model, w, h)
    assert params[0] == params[1] == view["focal"], (params, view["focal"])
    assert name == view["image"], (name, view["image"])
    # TUM's camera-to-world rotation is the transpose of COLMAP's.
    qx, qy, qz, qw = line[4:8]
    Rt = rot(qw, qx, qy, qz)
    assert all(abs(Rt[a][b] - R[b][a]) < 1e-6 for a in range(3) for b in range(3)), (name, Rt, R)
header = open(ply, "rb").read(400).split(b"end_header")[0].decode()
vertices = int(header.split("element vertex ")[1].split()[0])
assert len(data(colmap + "/points3D.txt")) == vertices > 0, vertices
PY
if "$fleetcal" export "$cjob" --format colmap -o "$work/export/bad" 2>"$work/export.err"; then fail "export of calibrate job $cjob succeeded"; fi
grep -q "job $cjob is a calibrate job" "$work/export.err" || fail "export of a calibrate job: $(cat "$work/export.err")"
if "$fleetcal" export "$run.e9999" --format tum -o "$work/export/bad" 2>"$work/export.err"; then fail "export of an unknown job succeeded"; fi
grep -q "job $run.e9999 is not known" "$work/export.err" || fail "export of an unknown job: $(cat "$work/export.err")"

# Multi-scene concurrent calibration: one adapter for the group, an evaluate per scene.
grun=$("$fleetcal" submit "$work/segs/segments.txt" --config "$work/run.json" --group-size 3 --tag group) || fail "group submit"
gst=$(e2e_wait_run "$grun") || fail "group run did not finish"
python3 - "$gst" <<'PY' || fail "group run"
import json, sys
s = json.loads(sys.argv[1])
cal = [j for j in s["jobs"] if j["kind"] == "calibrate"]
ev = [j for j in s["jobs"] if j["kind"] == "evaluate"]
assert len(cal) == 1 and len(cal[0]["scenes"]) == 3, cal
assert len(ev) == 3 and all(j["state"] == "succeeded" for j in s["jobs"]), s["jobs"]
PY
for scene in $scenes; do
  "$fleetcal" pull "$scene" --run "$grun" -o "$work/gpull/$scene" >/dev/null || fail "group pull $scene"
done
# The same adapter for every scene of the group.
[[ $(sha256sum "$work"/gpull/*/adapter.safetensors | cut -d' ' -f1 | sort -u | wc -l) == 1 ]] || fail "group adapters differ"

"$fleetcal" store check --db "$work/db" >/dev/null || fail "store check"
echo "e2e ok: run $run and group run $grun"
