#!/usr/bin/env bash
# Train the six SCN checkpoints (n = 2, 3, 4; action P(tau | M, a) and context P(tau | M)) on the
# paper-scale datasets of scripts/make_datasets.sh (data/X_{C,R}{2,3,4}.h5, 100,000 experiments
# each), into OUT_DIR (default models_next/, git-ignored; copy a finished model to assets/models/
# and rebuild the reports with scripts/model_accuracy.sh). Resumable: every checkpoint is written
# at each epoch end and every SAVE_EVERY seconds mid-epoch; rerunning this script continues each
# model from its checkpoint with the recorded options (`train --resume`), bit for bit, and skips
# finished ones. Run it in the background:
#   nohup bash scripts/train_models.sh > models_next/train.log 2>&1 &
# Usage: bash scripts/train_models.sh [OUT_DIR] [BATCH] [EPOCHS] [SAVE_EVERY]
# Settings: every training example of the project's protocol (stride 1, inside) each epoch, 5 % of
# the training experiments held out for validation, RMSProp alpha 0.99, LR 1e-3 halved after
# 3 epochs without training-loss improvement, stopping below 1e-5 or after EPOCHS (default 30);
# BATCH default 10,000 (the paper's). Compute (measured rates, reports/bench_train.json and the
# README): n = 4 has ~9.3M training windows per dataset, 18.6M per epoch for X_C,4 + X_R,4; at
# R examples/s an epoch takes 18.6M / R s (about 31 min at 10k examples/s on a quiet 2-core
# machine), so 30 epochs of the n = 4 action model alone is ~15 h there.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-models_next}; BATCH=${2:-10000}; EPOCHS=${3:-30}; SAVE=${4:-300}
mkdir -p "$OUT"
for n in 2 4 3; do
  for kind in action context; do
    ck=$OUT/scn_n${n}_${kind}.safetensors
    if [ -f "$ck" ]; then
      .venv/bin/scn-mujoco train --out "$ck" --resume --save-every "$SAVE"
    else
      flag=""; [ "$kind" = context ] && flag="--no-action"
      .venv/bin/scn-mujoco train --agents "$n" --dataset data/X_C${n}.h5 \
        --dataset data/X_R${n}.h5 --out "$ck" $flag --epochs "$EPOCHS" --batch-size "$BATCH" \
        --seed "$n" --val-fraction 0.05 --save-every "$SAVE"
    fi
  done
done
