#!/usr/bin/env bash
# Nightly regression runs end to end on loopback: a scheduler, two
# worker processes, two small synthetic segments, and `fleetcal nightly` four
# times against the same store:
#   1. a good config: the first nightly, nothing to compare with -> exit 0
#   2. the same config again -> exit 0, every metric bit-identical to run 1
#      (seeded, one torch thread per job: reruns are deterministic)
#   3. a planted regression (a learning rate that wrecks the adapter) -> exit 1;
#      stdout and the JSON summary name the regressed scenes and metrics, the
#      HTML report has them and inline SVG plots. Which metrics regress depends
#      on the base model: with the shipped tiny model ATE sits near its ceiling
#      (the test trajectory's spread) either way; the wrecked adapter raised
#      dusk-5-001's AFE from 35.2 % to 44.8 % (the earlier 200-step model
#      showed it in the pairwise point error instead, 14-42 % worse).
#   4. the good config again -> exit 0, compared with run 2: a nightly that
#      regressed never becomes the reference
#   tests/e2e_nightly.sh BUILD_DIR
set -euo pipefail
source "$(dirname "$0")/e2e_lib.sh"
e2e_init "${1:-build}" e2e-nightly
"$fleetcal" synth --out "$work/segs" --segments 2 --frames 40 --size 128x96 --domain dusk --seed 5 >/dev/null

model=$(e2e_base_model)
# One torch thread per job and fixed seeds (sample_seed, train.seed): the same
# config gives the same numbers whichever worker runs a job.
e2e_nightly_config "$model" 2 0.001 0.00001 > "$work/good.json"
# The planted regression: a constant learning rate 10x the default's peak
# throws the adapter far from the base model (still finite: every job succeeds).
e2e_nightly_config "$model" 3 0.01 0.01 > "$work/bad.json"

e2e_start_cluster

nightly() {  # N CONFIG -> exit code of `fleetcal nightly`; report N.html, summary N.json, stdout N.out
  local rc=0
  "$fleetcal" nightly --suite "$work/segs/segments.txt" --config "$2" --report "$work/$1.html" \
    --timeout-min 10 > "$work/$1.out" 2> "$work/$1.log" || rc=$?
  echo $rc
}
summary() { python3 -c 'import json,sys; s=json.load(open(sys.argv[1])); print(eval(sys.argv[2]))' "$work/$1.json" "$2"; }

rc=$(nightly 1 "$work/good.json")
[[ $rc == 0 ]] || fail "first nightly exited $rc"
[[ $(summary 1 's["previous_run"]') == None ]] || fail "first nightly had a previous run"
run1=$(summary 1 's["run"]')

rc=$(nightly 2 "$work/good.json")
[[ $rc == 0 ]] || fail "unchanged rerun exited $rc"
grep -q "no regression over 2 scenes (vs $run1)" "$work/2.out" || fail "rerun not compared with $run1"
run2=$(summary 2 's["run"]')
# Deterministic: the calibrated and pretrained metrics of both runs are equal, bit for bit.
python3 - "$work/1.json" "$work/2.json" <<'PY' || fail "the unchanged rerun gave other numbers"
import json, sys
a, b = (json.load(open(p)) for p in sys.argv[1:])
sa = {s["scene"]: s for s in a["scenes"]}
sb = {s["scene"]: s for s in b["scenes"]}
assert sa.keys() == sb.keys() and len(sa) == 2, (sa.keys(), sb.keys())
for k in sa:
    assert "ate_m" in sa[k]["calibrated"], sa[k]
    assert sa[k]["calibrated"] == sb[k]["calibrated"], (k, sa[k]["calibrated"], sb[k]["calibrated"])
    assert sa[k]["pretrained"] == sb[k]["pretrained"], (k, sa[k]["pretrained"], sb[k]["pretrained"])
PY

rc=$(nightly 3 "$work/bad.json")
[[ $rc == 1 ]] || fail "planted regression exited $rc, not 1"
[[ $(summary 3 's["previous_run"]') == "$run2" ]] || fail "regression run not compared with $run2"
[[ $(summary 3 's["regression"]') == True ]] || fail "summary does not flag the regression"
[[ $(summary 3 'len(s["failed_jobs"])') == 0 ]] || fail "jobs failed in the regression run"
# The regressions, named on stdout, in the summary and in the report: worse
# than run 2 by more than both thresholds (default ATE 10 % and 1 cm).
[[ $(summary 3 's["thresholds"]["relative"], s["thresholds"]["abs_ate_m"]') == "(0.1, 0.01)" ]] || fail "thresholds"
findings=$(summary 3 '"\n".join(f["scene"] + ": " + f["metric"] for f in s["findings"] if f["versus"] == "last_nightly" and f["now"] > 1.1 * f["before"])')
[[ -n $findings ]] || fail "no regression found"
[[ $(grep -c "^REGRESSION " "$work/3.out") == $(wc -l <<< "$findings") ]] || fail "stdout and summary disagree"
while read -r finding; do
  grep -q "^REGRESSION $finding " "$work/3.out" || fail "stdout does not name '$finding'"
  grep -q "<li>$finding " "$work/3.html" || fail "report does not name '$finding'"
done <<< "$findings"
grep -q "regression(s)" "$work/3.html" || fail "report has no verdict"
[[ $(grep -o "<svg" "$work/3.html" | wc -l) -ge 4 ]] || fail "report lacks its inline SVG plots"
if grep -Eq "<(script|link|img)[ >]" "$work/3.html"; then fail "report is not self-contained"; fi

rc=$(nightly 4 "$work/good.json")
[[ $rc == 0 ]] || fail "good config after the regression exited $rc"
[[ $(summary 4 's["previous_run"]') == "$run2" ]] || fail "run 4 compared with $(summary 4 's["previous_run"]'), not $run2"
grep -q "1 later one(s) regressed" "$work/4.log" || fail "run 4 does not say that a later nightly regressed"

"$fleetcal" store check --db "$work/db" >/dev/null || fail "store check"
echo "e2e nightly ok: $run1 == $run2, regression caught ($(tr '\n' ',' <<< "$findings")), $(summary 4 's["run"]') vs $run2"
