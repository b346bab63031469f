#!/usr/bin/env bash
# Does a more accurate predictor change what SCN does to the crowd? The study arm of
# scripts/relative_features.sh run again with the relative action model continued to 5 epochs
# (scripts/relative_epochs.sh: held-out X_C,4 tau_1 0.736 against 0.688 after 1 epoch and 0.694
# for the shipped model). Settings fixed before any result of this arm: the committed atrium
# n = 4 study (200 scenarios, seeds 0 and 2017, `leave` and `stay`, planners scn and straight),
# SCN on the 5-epoch relative action model, the crowd's certainty measured with the shipped
# evaluation models (links, as in assets/models/relative). Compare with
#   python scripts/compare_study_arms.py reports/study_atrium reports/study_atrium_relative_ep5_n4
#   python scripts/compare_study_arms.py reports/study_atrium_relative_n4 reports/study_atrium_relative_ep5_n4
# Resumable (evaluate skips finished scenarios). Usage: bash scripts/relative_epochs_study.sh
set -euo pipefail
cd "$(dirname "$0")/.."
E=models_next/rel_epochs/ep5 R=assets/models/relative_ep5
source scripts/model_set.sh
model_set "$R" "$E/scn_n4_action" "$E/scn_n4_context" relative_n4_context
study_arm "$R" reports/study_atrium_relative_ep5_n4 --workers 2
