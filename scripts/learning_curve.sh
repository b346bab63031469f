#!/usr/bin/env bash
# Learning curves of the action model (issue: data, model size or compute?), resumable.
# Usage: [POINTS="E:H ..."] [THREADS=T] bash scripts/learning_curve.sh OUT_DIR STEPS N DATASET...
#   e.g. bash scripts/learning_curve.sh lc_C4 400 4 data/X_C4.h5 (one arena) or with
#   data/X_R4.h5 too; every point uses the same datasets. OUT_DIR gets one checkpoint per point,
#   lc_n{N}_e{EXAMPLES}_h{HIDDEN}.safetensors, and its log.
# POINTS (default "50000:80 200000:80 200000:160 1000000:80"): EXAMPLES:HIDDEN pairs, EXAMPLES a
# training subset per dataset or "all" (every training window). Every hidden-80 point gets the
# same optimizer-step budget STEPS at batch 1,000; a point of another hidden size gets the same
# time inside training steps as the hidden-80 point of its subset took (--max-train-s, equal
# compute), so list that hidden-80 point first. Two instances with disjoint POINTS may run side
# by side in one OUT_DIR (THREADS=1 each on 2 cores). The
# validation split (5 % of the training experiments, 20,000 examples per dataset) is evaluated at
# every epoch end and at the step budget. Killed jobs resume from the last checkpoint
# (--save-every 120 s): run the same command again. Report: python scripts/learning_curve.py OUT_DIR
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=$1; STEPS=$2; N=$3; shift 3
ds=""; for f in "$@"; do ds="$ds --dataset $f"; done
mkdir -p "$OUT"
train_s() {  # time inside training steps recorded in a checkpoint's sidecar [s]
  .venv/bin/python -c "import json,sys; print(json.load(open(sys.argv[1]))['training']['state']['train_s'])" "$1"
}
threads=""; [ -n "${THREADS:-}" ] && threads="--threads $THREADS"
for point in ${POINTS:-50000:80 200000:80 200000:160 1000000:80}; do
  E=${point%%:*}; H=${point##*:}
  subset="--max-examples $E"; [ "$E" = all ] && subset=
  ck=$OUT/lc_n${N}_e${E}_h${H}.safetensors
  budget="--max-steps $STEPS"
  if [ "$H" != 80 ]; then
    ref=$OUT/lc_n${N}_e${E}_h80.json
    budget="--max-train-s $(train_s "$ref")"
  fi
  if [ -f "$ck" ]; then
    .venv/bin/scn-mujoco train --out "$ck" --resume $budget --save-every 120 --no-test $threads \
      >> "$OUT/lc_n${N}_e${E}_h${H}.log" 2>&1
  else
    .venv/bin/scn-mujoco train --agents $N $ds --out "$ck" $subset --hidden "$H" \
      --batch-size 1000 --epochs 1000 --seed 4 --val-fraction 0.05 --max-val-examples 20000 \
      $budget --save-every 120 --no-test $threads >> "$OUT/lc_n${N}_e${E}_h${H}.log" 2>&1
  fi
done
echo "learning curve points done"
