#!/usr/bin/env bash
# The counterfactual-branch bound I(tau; a | S) and the shipped models' gains on the same windows
# for every arena and n (scripts/counterfactual_braids.py, 1,000 fresh states, seed 301 — the
# atrium n = 4 case with more models is in scripts/counterfactual_actions.sh) ->
# reports/counterfactual_branches.md. Per setting the result lands in
# models_next/branches/ARENA_N.json, and a setting whose file exists is not recomputed.
# About 5 min per setting on one core.
# Usage: bash scripts/counterfactual_branches.sh
set -euo pipefail
cd "$(dirname "$0")/.."
out=models_next/branches
mkdir -p "$out"
for arena in atrium hallway; do
  for n in 2 3 4; do
    [ -f "$out/${arena}_${n}.json" ] && continue
    .venv/bin/python scripts/counterfactual_braids.py --states 1000 --seed 301 --arena "$arena" \
      --agents "$n" --models "assets/models/scn_n${n}_action.safetensors:assets/models/scn_n${n}_context.safetensors" \
      --json "$out/${arena}_${n}.json" > /dev/null
  done
done
.venv/bin/python - "$out" <<'PY'
import json, sys
from pathlib import Path
rows = ["# Counterfactual branches: what the action can tell, against what the models use", "",
        "Produced by `bash scripts/counterfactual_branches.sh` (per setting: "
        "`python scripts/counterfactual_braids.py --states 1000 --seed 301 --arena A --agents N "
        "--models <shipped pair>`). Per fresh state, the scene is replayed once per candidate "
        "action of the planning agent; the entropy of the braid word over the 31 branches is "
        "exactly I(tau; a | S) for a uniformly drawn candidate (the physics is deterministic) "
        "and bounds I(tau; a | M) for any model. Beside it the shipped models on the same "
        "windows: mean log P, the gain of the action model over the context model, and over "
        "its own mixture over the 31 candidates (a single-model estimate of I(tau; a | M)).", "",
        "| arena | n | states | I(tau; a \\| S) [nats] | one word in all 31 branches | distinct words | "
        "log P(tau \\| M, a) | log P(tau \\| M) | gain vs context model | gain vs own mixture |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
for arena in ("atrium", "hallway"):
    for n in (2, 3, 4):
        p = Path(sys.argv[1]) / f"{arena}_{n}.json"
        r = json.loads(p.read_text())
        m = r["models"][0]
        rows.append(f"| {arena} | {n} | {r['states']} | {r['bound_nats']:.2f} | "
                    f"{r['share_one_word']:.2f} | {r['mean_distinct_words']:.1f} | "
                    f"{m['mean_log_prob_action_nats']:.2f} | {m['mean_log_prob_context_nats']:.2f} | "
                    f"{m['info_gain_nats']:.2f} | {m['gain_over_own_mixture_nats']:.2f} |")
Path("reports/counterfactual_branches.md").write_text("\n".join(rows) + "\n")
PY
echo "wrote reports/counterfactual_branches.md"
