#!/usr/bin/env bash
# Champion adapters through the nightly gate end to end on loopback: a
# scheduler, two worker processes, two small synthetic segments and
# `fleetcal nightly --promote` twice against the same store:
#   1. a good config: the first nightly; each scene's first adapter is its
#      champion (a fresh store has nothing approved to protect)
#   2. a planted regression milder than e2e_nightly.sh's (3x the good
#      config's peak learning rate, held to the last step: it damages some
#      scenes' adapters and not others, where one that wrecks them all would
#      leave nothing to promote);
#      the scenes the gate flags keep night 1's adapter as champion, the
#      others get night 2's (the test needs at least one of each)
# Then: `pull` of each scene returns those bytes (compared with the run's own
# adapter), `fleetcal adapters` shows both nights with their aliases,
# `fleetcal compare` names the regressed scene and metric in text and JSON,
# and `fleetcal store check` passes.
#   tests/e2e_promote.sh BUILD_DIR
set -euo pipefail
source "$(dirname "$0")/e2e_lib.sh"
e2e_init "${1:-build}" e2e-promote
"$fleetcal" synth --out "$work/segs" --segments 2 --frames 40 --size 128x96 --domain dusk --seed 5 >/dev/null
model=$(e2e_base_model)
e2e_nightly_config "$model" 2 0.001 0.00001 > "$work/good.json"
e2e_nightly_config "$model" 3 0.003 0.003 > "$work/bad.json"
e2e_start_cluster

nightly() {  # N CONFIG -> exit code; report N.html, summary N.json, stdout N.out
  local rc=0
  "$fleetcal" nightly --promote --suite "$work/segs/segments.txt" --config "$2" \
    --report "$work/$1.html" --timeout-min 10 > "$work/$1.out" 2> "$work/$1.log" || rc=$?
  echo $rc
}
summary() { python3 -c 'import json,sys; s=json.load(open(sys.argv[1])); print(eval(sys.argv[2]))' "$work/$1.json" "$2"; }

[[ $(nightly 1 "$work/good.json") == 0 ]] || fail "first nightly failed"
run1=$(summary 1 's["run"]')
[[ $(nightly 2 "$work/bad.json") == 1 ]] || fail "the planted regression did not fail the nightly"
run2=$(summary 2 's["run"]')
held=$(summary 2 '" ".join(sorted(h["scene"] for h in s["promotion"]["held_back"]))')
promoted=$(summary 2 '" ".join(sorted(s["promotion"]["promoted"]))')
[[ -n $held ]] || fail "no scene was held back"
[[ -n $promoted ]] || fail "no scene was promoted (the test needs one of each; held back: $held)"
for scene in $held; do
  grep -q "^HELD BACK $scene" "$work/2.out" || fail "stdout does not say $scene was held back"
  grep -q "<li>$scene: <b>held back</b>" "$work/2.html" || fail "report does not say $scene was held back"
done
for scene in $promoted; do
  grep -q "^PROMOTED $scene" "$work/2.out" || fail "stdout does not say $scene was promoted"
done

# What a fleet pulls: the champion, byte for byte the adapter of the right night.
for scene in $held $promoted; do
  want=$run2
  [[ " $held " == *" $scene "* ]] && want=$run1
  "$fleetcal" pull "$scene" -o "$work/champion/$scene" >/dev/null || fail "pull $scene"
  "$fleetcal" pull "$scene" --run "$want" -o "$work/expected/$scene" >/dev/null || fail "pull $scene --run $want"
  cmp -s "$work/champion/$scene/adapter.safetensors" "$work/expected/$scene/adapter.safetensors" \
    || fail "pull $scene did not return the adapter of $want"
  "$fleetcal" pull "$scene" --candidate -o "$work/candidate/$scene" >/dev/null || fail "pull --candidate"
  "$fleetcal" pull "$scene" --run "$run2" -o "$work/night2/$scene" >/dev/null || fail "pull --run $run2"
  cmp -s "$work/candidate/$scene/adapter.safetensors" "$work/night2/$scene/adapter.safetensors" \
    || fail "the candidate of $scene is not night 2's adapter"
  "$fleetcal" adapters "$scene" --json > "$work/adapters-$scene.json" || fail "adapters $scene"
  python3 - "$work/adapters-$scene.json" "$run1" "$run2" "$want" <<'PY' || fail "adapters $scene"
import json, sys
a = json.load(open(sys.argv[1]))["adapters"]
run1, run2, want = sys.argv[2:]
by_run = {x["run"]: x for x in a}
assert set(by_run) == {run1, run2}, by_run.keys()
assert all(len(x["base_sha256"]) == 64 and len(x["config_sha256"]) == 64 for x in a), a
assert by_run[want]["aliases"][0] == "champion", a
assert "candidate" in by_run[run2]["aliases"], a
assert "ate_m" in by_run[run2]["metrics"]["calibrated"], a
PY
  "$fleetcal" adapters "$scene" | grep -q "champion" || fail "adapters $scene text shows no champion"
done
out=$("$fleetcal" pull no-such-scene -o "$work/none" 2>&1) && fail "pull of an unknown scene succeeded"
grep -q "scene no-such-scene has no champion" <<< "$out" || fail "pull error: $out"
grep -q -- "--candidate" <<< "$out" || fail "pull error does not say how to get a candidate: $out"

# compare names the regressed scene and metric, as the nightly's findings do.
rc=0; "$fleetcal" compare "$run1" "$run2" > "$work/compare.out" || rc=$?
[[ $rc == 1 ]] || fail "compare exited $rc on a regression"
rc=0; "$fleetcal" compare "$run1" "$run2" --json > "$work/compare.json" || rc=$?
while read -r scene metric; do
  grep -Eq "^REGRESSION +$scene +calibrated +$metric " "$work/compare.out" || fail "compare text lacks $scene $metric"
  python3 -c 'import json,sys; c=json.load(open(sys.argv[1])); sys.exit(0 if any(r["scene"]==sys.argv[2] and r["metric"]==sys.argv[3] and r["variant"]=="calibrated" and not r["passes"] for r in c["metrics"]) else 1)' \
    "$work/compare.json" "$scene" "$metric" || fail "compare JSON lacks $scene $metric"
done < <(summary 2 '"\n".join(f["scene"] + " " + f["metric"] for f in s["findings"] if f["versus"] == "last_nightly")')

"$fleetcal" store check --db "$work/db" >/dev/null || fail "store check"
echo "e2e promote ok: held back [$held] on $run1, promoted [$promoted] to $run2"
