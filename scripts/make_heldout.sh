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
DIR=${1:-data} PREFIX=heldout_X_ SEED0=101 INFO=0 bash scripts/make_datasets.sh "${2:-2000}" "${3:-2}"
