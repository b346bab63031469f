#!/usr/bin/env bash
# The committed evaluation study (issue 12): the paper's experiments (section VII) with the
# straight-line control, on the shipped checkpoints (assets/models/scn_n{2,3,4}_context and
# scn_n{3,4}_action; report.json/.md name the files and their sha256).
#
#   for each seed in SEEDS (fixed before any result was seen):
#     atrium and hallway, n = 3 and 4, 200 scenarios, planners scn and straight, arrival
#     rules leave and stay                      -> reports/study_{arena}[_seed{S}]/
#   seed 0 only: the lambda sweep, atrium n = 4, lambda 0..1, planners scn and straight,
#     arrival rule stay                          -> reports/study_atrium_lambda/
#
# Each command resumes when rerun (finished scenarios are skipped, the report is rebuilt); a
# folder made with other arguments is refused. The simulated trajectories (runs/) are not
# committed (about 40 MB per folder); report.json and samples.npz hold every per-scenario number.
# Extra arguments are passed to every command, e.g. `scripts/run_study.sh --workers 2`.
# `scripts/run_study.sh --workers 2 --dry-run` prints the measured cost estimate of each command.
# Environment (defaults: the full committed study): SEEDS="0 2017", AGENTS=3,4, LAMBDA=1 (0 skips
# the lambda sweep), TAG="" (appended to every folder name, e.g. a partial rerun after some of the
# checkpoints were retrained: AGENTS=4 SEEDS=0 LAMBDA=0 TAG=_retrained_n4).
set -euo pipefail
cd "$(dirname "$0")/.."
export MUJOCO_GL="${MUJOCO_GL:-egl}"
CLI=.venv/bin/scn-mujoco
read -r -a SEEDS <<< "${SEEDS:-0 2017}"
AGENTS=${AGENTS:-3,4}
LAMBDA=${LAMBDA:-1}
TAG=${TAG:-}
SCENARIOS=200
LAMBDAS=0,0.2,0.4,0.6,0.8,1

for seed in "${SEEDS[@]}"; do
  suffix=""
  if [ "$seed" != 0 ]; then suffix="_seed${seed}"; fi
  for arena in atrium hallway; do
    echo "== $(date -u +%H:%M:%S) ${arena} seed ${seed}" >&2
    "$CLI" evaluate --agents "$AGENTS" --scenarios "$SCENARIOS" --arena "$arena" --seed "$seed" \
      --planner scn,straight --arrived leave,stay --out "reports/study_${arena}${TAG}${suffix}" "$@"
  done
  if [ "$seed" = 0 ] && [ "$LAMBDA" != 0 ]; then
    echo "== $(date -u +%H:%M:%S) lambda sweep seed ${seed}" >&2
    "$CLI" evaluate --agents 4 --scenarios "$SCENARIOS" --arena atrium --seed "$seed" \
      --planner scn,straight --lambda "$LAMBDAS" --arrived stay \
      --out "reports/study_atrium_lambda${TAG}" "$@"
  fi
done
echo "== $(date -u +%H:%M:%S) done" >&2
