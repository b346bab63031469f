# Sourced by scripts that commit an alternative n = 4 model set for a study arm.
# model_set DIR ACTION CONTEXT CONTEXT_NAME: copy checkpoint ACTION (path without extension) to
# DIR/scn_n4_action and CONTEXT to DIR/CONTEXT_NAME (each .safetensors and .json, once), and link
# DIR/scn_n4_context and DIR/scn_n3_context to the shipped evaluation models, so that
# `evaluate --checkpoint-dir DIR` runs SCN on the new action model while the crowd's certainty is
# measured with the same models as the committed study.
model_set() {
  local dir=$1 f src dst ext
  mkdir -p "$dir"
  for f in "$2:scn_n4_action" "$3:$4"; do
    src=${f%%:*}; dst=$dir/${f#*:}
    [ -f "$dst.safetensors" ] || { cp "$src.safetensors" "$dst.safetensors"; cp "$src.json" "$dst.json"; }
  done
  for f in scn_n4_context scn_n3_context; do
    for ext in safetensors json; do [ -e "$dir/$f.$ext" ] || ln -s "../$f.$ext" "$dir/$f.$ext"; done
  done
}

# study_arm DIR OUT [EVALUATE OPTIONS...]: the committed atrium n = 4 study (200 scenarios, seeds
# 0 and 2017, `leave` and `stay`, planners scn and straight) with `--checkpoint-dir DIR`, into
# OUT (seed 0) and OUT_seed2017; resumable. Compare an arm with the committed study by
# `python scripts/compare_study_arms.py reports/study_atrium OUT`.
study_arm() {
  local dir=$1 out=$2 seed suffix
  shift 2
  for seed in 0 2017; do
    suffix=""; [ "$seed" != 0 ] && suffix="_seed${seed}"
    MUJOCO_GL="${MUJOCO_GL:-egl}" .venv/bin/scn-mujoco evaluate --agents 4 --scenarios 200 \
      --arena atrium --seed "$seed" --planner scn,straight --arrived leave,stay --quiet \
      --checkpoint-dir "$dir" --out "${out}${suffix}" "$@"
  done
}
