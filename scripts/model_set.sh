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
