#!/usr/bin/env bash
# Fine-tuning the shipped n = 4 action model on counterfactual branches, with and without a loss
# that contrasts the branches of one state (scripts/contrastive_branches.py) -> the figures in
# reports/contrastive_branches.md. Settings fixed before any result was seen:
#   data     8,000 fresh atrium states x 31 candidate actions (scenario seeds 1000-1015 and
#            2000-2015, 250 states each; never used elsewhere), two processes side by side
#   runs     from assets/models/scn_n4_action, RMSProp lr 1e-4, 3 epochs, 8 states (248
#            branches) per batch, seed 0, one thread each, side by side: contrast (weight 1)
#            and the control (weight 0: the branches' cross-entropy alone)
#   scored   on the counterfactual branches of 1,000 other states (seed 301, the bound's) and on
#            the held-out X_C,4 / X_R,4 (seeds 105 / 106, all 2,000 experiments), against the
#            shipped context model (the info gain of issue 11)
# Resumable: finished files are kept. Usage: bash scripts/contrastive_branches.sh
set -euo pipefail
cd "$(dirname "$0")/.."
PY=.venv/bin/python CLI=.venv/bin/scn-mujoco
D=models_next/contrast M=assets/models
mkdir -p "$D"
for sd in 1000 2000; do
  [ -f "$D/branches_$sd.npz" ] || $PY scripts/contrastive_branches.py make --states 4000 \
    --seed $sd --out "$D/branches_$sd.npz" > "$D/make_$sd.log" 2>&1 &
done
wait
for w in 1 0; do
  [ -f "$D/weight$w.safetensors" ] || $PY scripts/contrastive_branches.py train \
    --data "$D/branches_1000.npz" "$D/branches_2000.npz" --init $M/scn_n4_action.safetensors \
    --out "$D/weight$w.safetensors" --weight $w --epochs 3 --states-per-batch 8 --lr 1e-4 \
    --seed 0 --threads 1 > "$D/train_weight$w.log" 2>&1 &
done
wait
[ -f "$D/branches_eval.json" ] || $PY scripts/counterfactual_braids.py --states 1000 --seed 301 \
  --arena atrium --agents 4 --json "$D/branches_eval.json" \
  --models "$D/weight1.safetensors:$M/scn_n4_context.safetensors" \
  "$D/weight0.safetensors:$M/scn_n4_context.safetensors" \
  "$M/scn_n4_action.safetensors:$M/scn_n4_context.safetensors" > "$D/branches_eval.md"
for w in 1 0; do
  for arena in C R; do
    out=$D/eval_weight${w}_${arena}.json
    [ -f "$out" ] || "$CLI" model evaluate --agents 4 --dataset "data/heldout_X_${arena}4.h5" \
      --checkpoint "$D/weight$w.safetensors" --context-checkpoint $M/scn_n4_context.safetensors \
      --split all --spread-windows 500 --json "$out" > /dev/null
  done
done
