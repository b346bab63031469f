#!/usr/bin/env bash
# Held-out datasets for the accuracy reports (issue 11): seeds 101-106, never used for training,
# validation or testing (the training datasets of scripts/make_datasets.sh use seeds 1-6), 2,000
# experiments each, into DIR/heldout_X_{C,R}{2,3,4}.h5 (default data/, git-ignored). Resumable;
# the generator is deterministic, so a rerun reproduces the files byte for byte. About 6 min on
# a quiet 2-core machine with 2 workers.
# Usage: bash scripts/make_heldout.sh [DIR] [EXPERIMENTS] [WORKERS]
# Then: bash scripts/model_accuracy.sh DIR all reports/model_accuracy assets/models heldout_X_
set -euo pipefail
cd "$(dirname "$0")/.."
DIR=${1:-data}; E=${2:-2000}; W=${3:-2}
mkdir -p "$DIR"
seed=101
for n in 2 3 4; do
  for arena in atrium hallway; do
    tag=$([ "$arena" = atrium ] && echo C || echo R)
    out=$DIR/heldout_X_${tag}${n}.h5
    resume=""; [ -e "$out.partial" ] && resume="--resume"
    [ -e "$out" ] || .venv/bin/scn-mujoco dataset generate --arena "$arena" --agents "$n" \
      --experiments "$E" --seed "$seed" --out "$out" --workers "$W" $resume
    seed=$((seed + 1))
  done
done
