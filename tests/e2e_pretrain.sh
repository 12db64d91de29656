#!/usr/bin/env bash
# `fleetcal pretrain` end to end on a tiny model: the checkpoints a long
# background run depends on. Checks that
#   - a 3D run and a CroCo (cross-view completion) run each write their
#     checkpoint (weights, optimizer state, step; the completion head for
#     CroCo) at every --save-every and at the end;
#   - a run stopped by its time budget and resumed continues its schedule:
#     its curve goes on from the step it stopped at (no step twice), with the
#     learning rate an uninterrupted run has at the same steps, and ends at
#     --steps;
#   - --size with --init trains the loaded weights at another input;
#   - a 3D run starts from CroCo's weights (--init), and its weights move;
#   - --resume without a checkpoint is refused, naming the missing file.
#   tests/e2e_pretrain.sh BUILD_DIR
set -euo pipefail
source "$(dirname "$0")/e2e_lib.sh"
e2e_init "${1:-build}" e2e-pretrain

"$fleetcal" synth --out "$work/data" --segments 2 --frames 16 --size 64x48 --domain day --seed 9 \
  > "$work/synth.log" 2>&1 || fail "synth"
common=(--train "$work/data/segments.txt" --eval "$work/data/segments.txt"
  --enc 32/1/2 --dec 32/1/2 --batch 2 --max-gap 3 --eval-gaps 1 2 --eval-pairs 2 --eval-every 10
  --log-every 1 --warmup 4 --lr 1e-3 --threads 1 --seed 3)
check_checkpoint() {  # PREFIX STEP [completion]
  local f
  for f in "$1.safetensors" "$1.json" "$1.optim.pt" "$1.state.json" "$1_curve.csv"; do
    [[ -s $f ]] || fail "$f missing after the run"
  done
  [[ ${3:-} != completion || -s $1.completion_head.pt ]] || fail "$1.completion_head.pt missing"
  python3 -c 'import json,sys; s=json.load(open(sys.argv[1])); assert s["step"]==int(sys.argv[2]), s' \
    "$1.state.json" "$2" || fail "$1.state.json does not say step $2"
}

# CroCo, then a 3D run from its weights (each saving every 5 steps).
"$fleetcal" pretrain "${common[@]}" --size 64x48 --objective croco --steps 12 --save-every 5 --out "$work/croco" \
  > "$work/croco.log" 2>&1 || fail "croco pretraining"
check_checkpoint "$work/croco" 12 completion
"$fleetcal" pretrain "${common[@]}" --steps 30 --save-every 5 --init "$work/croco.safetensors" \
  --out "$work/full" > "$work/full.log" 2>&1 || fail "3D pretraining from CroCo's weights"
check_checkpoint "$work/full" 30
cmp -s "$work/croco.safetensors" "$work/full.safetensors" && fail "the 3D run left CroCo's weights unchanged"

# The same run, stopped by a budget far shorter than its 30 steps, then resumed.
"$fleetcal" pretrain "${common[@]}" --steps 30 --save-every 5 --init "$work/croco.safetensors" \
  --out "$work/part" --max-minutes 0.0001 > "$work/part1.log" 2>&1 || fail "the budgeted run"
stopped=$(python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["step"])' "$work/part.state.json")
(( stopped >= 1 && stopped < 30 )) || fail "the budgeted run stopped at step $stopped"
"$fleetcal" pretrain "${common[@]}" --steps 30 --save-every 5 --out "$work/part" --resume \
  > "$work/part2.log" 2>&1 || fail "--resume"
grep -q "resuming at step $stopped" "$work/part2.log" || fail "the resumed run does not say it resumes at $stopped"
check_checkpoint "$work/part" 30
python3 - "$work/full_curve.csv" "$work/part_curve.csv" "$stopped" <<'PY' || fail "the resumed curve"
import csv, sys
def rows(path):
    return [r for r in csv.DictReader(open(path)) if r["loss"] not in ("", "nan", "-nan")]
full = {int(r["step"]): float(r["lr"]) for r in rows(sys.argv[1])}
part = [(int(r["step"]), float(r["lr"])) for r in rows(sys.argv[2])]
steps = [s for s, _ in part]
assert steps == sorted(set(steps)), f"a step logged twice or out of order: {steps}"
assert steps[-1] == 30, f"the curve ends at {steps[-1]}"
stopped = int(sys.argv[3])
after = [(s, lr) for s, lr in part if s > stopped]
assert after, "nothing logged after the resume"
for s, lr in part:
    assert s in full, f"step {s} is not in the uninterrupted run's curve"
    assert abs(lr - full[s]) <= 1e-9 + 1e-6 * full[s], f"step {s}: lr {lr} resumed, {full[s]} uninterrupted"
PY

# The same weights trained at a larger input (RoPE has no grid size): the
# saved config says the new size; a size that is no multiple of the patch is refused.
"$fleetcal" pretrain "${common[@]}" --steps 3 --init "$work/croco.safetensors" --size 96x64 \
  --out "$work/wide" > "$work/wide.log" 2>&1 || fail "a 3D run at a larger input"
python3 -c 'import json,sys; c=json.load(open(sys.argv[1]))["constructor_args"]; assert c["img_size"]==[64,96], c["img_size"]' \
  "$work/wide.json" || fail "the run at 96x64 did not save its input size"
if "$fleetcal" pretrain "${common[@]}" --steps 3 --init "$work/croco.safetensors" --size 100x64 \
  --out "$work/odd" > "$work/odd.log" 2>&1; then
  fail "--size 100x64 (not a multiple of the patch) was accepted"
fi
grep -q "100x64" "$work/odd.log" || fail "the refusal does not name the size"

# Resuming what was never saved is refused, naming the file.
if "$fleetcal" pretrain "${common[@]}" --steps 30 --out "$work/never" --resume > "$work/never.log" 2>&1; then
  fail "--resume of a run never saved succeeded"
fi
grep -q "never" "$work/never.log" || fail "the refusal does not name the checkpoint"
echo "e2e_pretrain passed (budgeted run stopped at step $stopped of 30)"
