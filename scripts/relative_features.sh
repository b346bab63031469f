#!/usr/bin/env bash
# Relative action features (`train --action-features relative`) against the paper's positions, at
# equal compute, and what they do to the action's information gain -> reports/relative_features.md.
# Settings fixed before any result was seen:
#   small   X_C,4 with 20,000 experiments (seed 5, the first fifth of the shipped training data),
#           four models side by side two at a time (`--threads 1`): action and context, positions
#           and relative; 3 epochs, batch 1,000, seed 4, 5 % validation (5,508 steps each);
#           scored on the held-out X_C,4 (seed 105, all 2,000 experiments) and on the
#           counterfactual branches of scripts/counterfactual_braids.py (1,000 states, seed 301).
#   full    the shipped n = 4 recipe (scripts/train_models.sh: X_C,4 + X_R,4, 100,000 experiments
#           each, seeds 5 and 6, 1 epoch, batch 1,000, seed 4) with relative features, action and
#           context, into assets/models/relative/; scored on the held-out X_C,4 and X_R,4 (seeds
#           105, 106). They are an alternative set, not the shipped default.
# The relative context model reads its own constant-velocity extrapolation in the relative
# layout: the relative action model's architecture without the action, the fair baseline for
# its gain; the plain context model is scored beside it.
# Resumable: finished checkpoints and result files are kept. Usage: bash scripts/relative_features.sh
set -euo pipefail
cd "$(dirname "$0")/.."
CLI=.venv/bin/scn-mujoco
S=models_next/rel F=models_next/rel_full
mkdir -p data/small "$S" "$F" assets/models/relative
gen() {  # arena n experiments seed out
  [ -f "$5" ] && return 0
  resume=""; [ -e "$5.partial" ] && resume="--resume"
  "$CLI" dataset generate --arena "$1" --agents "$2" --experiments "$3" --seed "$4" --out "$5" \
    --workers 2 --no-progress $resume
}
train() {  # out features no_action datasets...
  local out=$1 feat=$2 ctx=$3; shift 3
  local ds=(); for d in "$@"; do ds+=(--dataset "$d"); done
  if [ -f "$out" ]; then "$CLI" train --out "$out" --resume --threads 1 --save-every 300
  else "$CLI" train --agents 4 "${ds[@]}" --out "$out" $ctx --action-features "$feat" \
      --batch-size 1000 --seed 4 --val-fraction 0.05 --save-every 300 --threads 1 $EPOCHS
  fi
}
evaluate() {  # action context dataset json
  [ -f "$4" ] || "$CLI" model evaluate --agents 4 --dataset "$3" --checkpoint "$1" \
    --context-checkpoint "$2" --split all --spread-windows 500 --json "$4" > /dev/null
}

# -- small: equal compute, four models
gen atrium 4 20000 5 data/small/X_C4.h5
gen atrium 4 2000 105 data/heldout_X_C4.h5
EPOCHS="--epochs 3"
for kind in action context; do
  ctx=""; [ $kind = context ] && ctx="--no-action"
  train "$S/${kind:0:1}_pos.safetensors" positions "$ctx" data/small/X_C4.h5 > "$S/${kind:0:1}_pos.log" 2>&1 &
  train "$S/${kind:0:1}_rel.safetensors" relative "$ctx" data/small/X_C4.h5 > "$S/${kind:0:1}_rel.log" 2>&1 &
  wait
done
for pair in "a_pos c_pos" "a_rel c_rel" "a_rel c_pos"; do
  set -- $pair
  evaluate "$S/$1.safetensors" "$S/$2.safetensors" data/heldout_X_C4.h5 "$S/eval_$1_$2.json"
done
[ -f "$S/branches.json" ] || .venv/bin/python scripts/counterfactual_braids.py --states 1000 \
  --seed 301 --arena atrium --agents 4 --json "$S/branches.json" \
  --models "$S/a_pos.safetensors:$S/c_pos.safetensors" "$S/a_rel.safetensors:$S/c_rel.safetensors" \
  "$S/a_rel.safetensors:$S/c_pos.safetensors" > /dev/null

# -- full: the shipped n = 4 recipe with relative features
gen atrium 4 100000 5 data/X_C4.h5
gen hallway 4 100000 6 data/X_R4.h5
gen hallway 4 2000 106 data/heldout_X_R4.h5
EPOCHS="--epochs 1 --no-test"
train "$F/scn_n4_action.safetensors" relative "" data/X_C4.h5 data/X_R4.h5 > "$F/action.log" 2>&1 &
train "$F/scn_n4_context.safetensors" relative "--no-action" data/X_C4.h5 data/X_R4.h5 > "$F/context.log" 2>&1 &
wait
# The committed pair (what the study arm runs): SCN reads the relative action model; the links
# to the shipped evaluation models keep the crowd's certainty measured as in the committed study.
R=assets/models/relative
source scripts/model_set.sh
model_set "$R" "$F/scn_n4_action" "$F/scn_n4_context" relative_n4_context
M=assets/models
for arena in C R; do
  evaluate $R/scn_n4_action.safetensors $R/relative_n4_context.safetensors \
    data/heldout_X_${arena}4.h5 "$F/eval_${arena}_rel_rel.json"
  evaluate $R/scn_n4_action.safetensors $M/scn_n4_context.safetensors \
    data/heldout_X_${arena}4.h5 "$F/eval_${arena}_rel_shipped.json"
  evaluate $M/scn_n4_action.safetensors $M/scn_n4_context.safetensors \
    data/heldout_X_${arena}4.h5 "$F/eval_${arena}_shipped.json"
done
[ -f "$F/branches.json" ] || .venv/bin/python scripts/counterfactual_braids.py --states 1000 \
  --seed 301 --arena atrium --agents 4 --json "$F/branches.json" \
  --models "$R/scn_n4_action.safetensors:$R/relative_n4_context.safetensors" \
  "$M/scn_n4_action.safetensors:$M/scn_n4_context.safetensors" > /dev/null
# The study arm: the committed atrium n = 4 study (same scenarios, seeds 0 and 2017, `stay` and
# `leave`) with SCN on the relative action model; compare with
# `python scripts/compare_study_arms.py reports/study_atrium reports/study_atrium_relative_n4`.
study_arm "$R" reports/study_atrium_relative_n4 --workers 2
.venv/bin/python scripts/relative_features_report.py "$S" "$F" > reports/relative_features.md
