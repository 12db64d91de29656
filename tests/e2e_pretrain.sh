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
#   - a 3d+croco run (both losses in one step) starts from CroCo's weights and
#     completion head (--init-head: its first completion figures are CroCo's
#     last), writes the head, a curve with its loss terms (the total is the 3D
#     loss plus --croco-weight times the completion loss) and both kinds of
#     held-out columns, resumes as the 3D run does, refuses a resume without
#     its head and restarts from the command line its checkpoint records;
#     --croco-weight 0 or below is refused, naming the option;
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

# A resumed curve (PART, stopped at STOPPED) against the uninterrupted run's
# (FULL): each step once and in order, on to 30, the same learning rates.
check_resumed_curve() {  # FULL PART STOPPED
  python3 - "$@" <<'PY'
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
check_resumed_curve "$work/full_curve.csv" "$work/part_curve.csv" "$stopped" || fail "the resumed curve"

# Both losses in one step, from CroCo's weights and completion head.
joint=(--objective 3d+croco --croco-weight 0.5 --steps 30 --save-every 5 --init "$work/croco.safetensors"
  --init-head "$work/croco.completion_head.pt")
"$fleetcal" pretrain "${common[@]}" "${joint[@]}" --out "$work/joint" > "$work/joint.log" 2>&1 \
  || fail "3d+croco pretraining from CroCo's weights and head"
check_checkpoint "$work/joint" 30 completion
cmp -s "$work/croco.completion_head.pt" "$work/joint.completion_head.pt" && fail "the 3d+croco run left the head unchanged"
python3 - "$work/croco_curve.csv" "$work/joint_curve.csv" "$work/data/segments.txt" 0.5 <<'PY' || fail "the 3d+croco curve"
import csv, math, sys
croco, joint = (list(csv.DictReader(open(p))) for p in sys.argv[1:3])
name, weight = sys.argv[3], float(sys.argv[4])
columns = ["step", "seconds", "lr", "loss", "loss_3d", "loss_completion",
           f"eval:{name}", f"motion:{name}", f"completion:{name}", f"stranger:{name}"]
assert list(joint[0].keys()) == columns, f"header {list(joint[0].keys())}"
evals = [r for r in joint if r[f"eval:{name}"] != ""]
assert [int(r["step"]) for r in evals] == [0, 10, 20, 30], [r["step"] for r in evals]
for r in evals:
    for c in ("eval", "completion", "stranger"):
        assert math.isfinite(float(r[f"{c}:{name}"])), f"step {r['step']}: {c} {r[f'{c}:{name}']}"
    assert r[f"motion:{name}"] != "", f"step {r['step']}: no motion ratio"
logged = [r for r in joint if r["loss"] not in ("", "nan", "-nan")]
assert [int(r["step"]) for r in logged if r[f"eval:{name}"] == ""] == list(range(1, 31)), "a step without its loss"
for r in logged:
    total, l3d, lc = float(r["loss"]), float(r["loss_3d"]), float(r["loss_completion"])
    assert lc > 0, f"step {r['step']}: completion loss {lc}"
    assert abs(total - (l3d + weight * lc)) <= 1e-4 * (abs(total) + 1), f"step {r['step']}: {total} != {l3d} + {weight} x {lc}"
# CroCo's last completion figures, with its weights and head: the loaded head.
last = [r for r in croco if r.get(f"completion:{name}", "") != ""][-1]
assert int(last["step"]) == 12, last
for c in ("completion", "stranger"):
    assert float(evals[0][f"{c}:{name}"]) == float(last[f"{c}:{name}"]), f"{c}: {evals[0]} at step 0, CroCo's {last}"
PY

# Stopped by a budget and resumed, as the 3D run; a resume needs the run's head.
"$fleetcal" pretrain "${common[@]}" "${joint[@]}" --out "$work/jpart" --max-minutes 0.0001 \
  > "$work/jpart1.log" 2>&1 || fail "the budgeted 3d+croco run"
jstopped=$(python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["step"])' "$work/jpart.state.json")
(( jstopped >= 1 && jstopped < 30 )) || fail "the budgeted 3d+croco run stopped at step $jstopped"
for f in safetensors json optim.pt state.json; do cp "$work/jpart.$f" "$work/nohead.$f"; done
if "$fleetcal" pretrain "${common[@]}" --objective 3d+croco --croco-weight 0.5 --steps 30 --out "$work/nohead" \
  --resume > "$work/nohead.log" 2>&1; then
  fail "a 3d+croco run resumed without its completion head"
fi
grep -q "completion head" "$work/nohead.log" || fail "the refusal does not name the completion head"
"$fleetcal" pretrain "${common[@]}" --objective 3d+croco --croco-weight 0.5 --steps 30 --save-every 5 \
  --out "$work/jpart" --resume > "$work/jpart2.log" 2>&1 || fail "--resume of 3d+croco"
grep -q "resuming at step $jstopped" "$work/jpart2.log" || fail "the resumed 3d+croco run does not say where"
check_checkpoint "$work/jpart" 30 completion
check_resumed_curve "$work/joint_curve.csv" "$work/jpart_curve.csv" "$jstopped" || fail "the resumed 3d+croco curve"
[[ $(head -1 "$work/jpart_curve.csv") == "$(head -1 "$work/joint_curve.csv")" ]] || fail "the resumed curve's header"

# The command line the checkpoint records starts the same run again (under
# another prefix, for 2 steps): it records the same command.
cmd=$(python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["command"])' "$work/joint.state.json")
[[ $cmd == *"--objective 3d+croco --mask-ratio 0.9 --croco-weight 0.5"* &&
   $cmd == *"--init-head $work/croco.completion_head.pt"* ]] || fail "the recorded command lacks 3d+croco's options: $cmd"
restart=${cmd/"--out $work/joint "/"--out $work/again "}
restart=${restart/" --steps 30 "/" --steps 2 "}
read -ra args <<< "${restart#fleetcal pretrain }"
"$fleetcal" pretrain "${args[@]}" > "$work/again.log" 2>&1 || fail "the recorded command"
again=$(python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["command"])' "$work/again.state.json")
[[ $again == "$restart" ]] || fail "the restarted run records another command: $again, not $restart"
check_checkpoint "$work/again" 2 completion
cmp -s "$work/joint.json" "$work/again.json" || fail "the restarted run's model is not the recorded run's (its config)"

# The completion loss's weight must be positive.
for w in 0 -1; do
  if "$fleetcal" pretrain "${common[@]}" --objective 3d+croco --croco-weight "$w" --steps 3 --out "$work/w$w" \
    > "$work/weight$w.log" 2>&1; then
    fail "--croco-weight $w was accepted"
  fi
  grep -q -- "--croco-weight must be > 0" "$work/weight$w.log" || fail "the refusal of $w does not name --croco-weight"
done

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
echo "e2e_pretrain passed (budgeted runs stopped at steps $stopped (3d) and $jstopped (3d+croco) of 30)"
