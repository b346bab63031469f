#!/usr/bin/env bash
# Does more compute raise the action's information gain, or accuracy? -> reports/relative_epochs.md
# The full-scale relative-features pair of scripts/relative_features.sh (action and context model,
# X_C,4 + X_R,4, 1 epoch = 19,483 steps) continued with `train --resume` to 2 and 3 epochs, the
# recipe otherwise unchanged (batch 1,000, RMSProp, LR 1e-3 with the plateau rule, seed 4).
# Settings fixed before any result was seen: epochs 2 and 3 both scored, each as a pair, on the
# held-out X_C,4 and X_R,4 (seeds 105, 106) and on the counterfactual branches (1,000 states,
# seed 301). Extended after the 3-epoch results (validation tau_1 still rising) to 4 and 5 epochs,
# each scored the same way as soon as it lands (branches in branches_epN.json).
# Starts from copies: models_next/rel_full and assets/models/relative stay as they are.
# Resumable: finished checkpoints and result files are kept. Usage: bash scripts/relative_epochs.sh
set -euo pipefail
cd "$(dirname "$0")/.."
CLI=.venv/bin/scn-mujoco
F=models_next/rel_full E=models_next/rel_epochs
mkdir -p "$E"
for kind in action context; do
  for f in scn_n4_$kind.safetensors scn_n4_$kind.json scn_n4_$kind.optim.safetensors; do
    [ -e "$E/run/$f" ] || { mkdir -p "$E/run"; cp "$F/$f" "$E/run/$f"; }
  done
done
train_to() {  # kind epochs
  local m=$E/run/scn_n4_$1 done=$E/ep$2/scn_n4_$1
  [ -f "$done.safetensors" ] && return 0
  "$CLI" train --out "$m.safetensors" --resume --epochs "$2" --threads 1 --save-every 300 \
    >> "$E/$1.log" 2>&1
  mkdir -p "$E/ep$2"
  # scn-mujoco reads the optimizer file named in the checkpoint's JSON beside it
  cp "$m.optim.safetensors" "$done.optim.safetensors"
  cp "$m.json" "$done.json.tmp" && cp "$m.safetensors" "$done.safetensors.tmp"
  mv "$done.json.tmp" "$done.json" && mv "$done.safetensors.tmp" "$done.safetensors"
}
evaluate() {  # epoch: the pair on both held-out sets
  for arena in C R; do
    out=$E/eval_ep$1_${arena}.json
    [ -f "$out" ] || "$CLI" model evaluate --agents 4 --dataset data/heldout_X_${arena}4.h5 \
      --checkpoint "$E/ep$1/scn_n4_action.safetensors" \
      --context-checkpoint "$E/ep$1/scn_n4_context.safetensors" --split all \
      --spread-windows 500 --json "$out" > /dev/null
  done
}
branches() {  # out pairs...
  local out=$1; shift
  [ -f "$out" ] || .venv/bin/python scripts/counterfactual_braids.py --states 1000 --seed 301 \
    --arena atrium --agents 4 --json "$out" --models "$@" > /dev/null
}
pair() { echo "$1/scn_n4_action.safetensors:$1/scn_n4_context.safetensors"; }
train_pair() {  # epochs
  train_to action $1 & a=$!
  train_to context $1 & c=$!
  wait $a; wait $c
}
train_pair 2; train_pair 3
evaluate 2; evaluate 3
branches "$E/branches.json" "$(pair $F)" "$(pair $E/ep2)" "$(pair $E/ep3)"
for ep in 4 5; do
  train_pair $ep; evaluate $ep; branches "$E/branches_ep$ep.json" "$(pair $E/ep$ep)"
done
echo done
