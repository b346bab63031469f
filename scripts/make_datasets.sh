#!/usr/bin/env bash
# Generate the six datasets of reports/dataset_info.md into data/ (git-ignored), then print their
# Table I analogues. Usage: bash scripts/make_datasets.sh [EXPERIMENTS] [WORKERS]
# Environment (scripts/make_heldout.sh uses it): DIR (default data), PREFIX (default X_), SEED0
# (the first dataset's seed, default 1; the six take SEED0..SEED0+5 in the order C2 R2 C3 R3 C4
# R4), INFO (default 1; 0 skips the Table I printout). Resumable: a `.partial` is continued.
set -euo pipefail
cd "$(dirname "$0")/.."
E=${1:-20000}
W=${2:-2}
DIR=${DIR:-data}; PREFIX=${PREFIX:-X_}; INFO=${INFO:-1}
mkdir -p "$DIR"
seed=${SEED0:-1}
files=()
for n in 2 3 4; do
  for arena in atrium hallway; do
    tag=$([ "$arena" = atrium ] && echo C || echo R)
    out=$DIR/${PREFIX}${tag}${n}.h5
    files+=("$out")
    resume=""; [ -e "$out.partial" ] && resume="--resume"
    [ -e "$out" ] || .venv/bin/scn-mujoco dataset generate --arena "$arena" --agents "$n" \
      --experiments "$E" --seed "$seed" --out "$out" --workers "$W" $resume
    seed=$((seed + 1))
  done
done
if [ "$INFO" != 0 ]; then
  for f in "${files[@]}"; do .venv/bin/scn-mujoco dataset info "$f"; done
fi
