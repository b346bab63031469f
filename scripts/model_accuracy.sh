#!/usr/bin/env bash
# Accuracy of the checkpoints in MODELS (default assets/models) on DATA_DIR/X_{C,R}{2,3,4}.h5
# (paper Tables II and III), under the project's window protocol (stride 1, inside) and under
# stride 4 (the protocol whose example counts come closest to the paper's Table I, see
# reports/window_protocols.md), with the action's information gain and the planner's entropy
# spread per dataset; into OUT.md and OUT.json (default reports/model_accuracy).
# Usage: bash scripts/model_accuracy.sh [DATA_DIR] [SPLIT] [OUT] [MODELS] [PREFIX]
#   DATA_DIR default data; SPLIT test (the files' test splits) or all (fresh held-out files);
#   PREFIX: dataset file prefix inside DATA_DIR (default X_, e.g. heldout_X_).
#   PREVIOUS: optional OUT.json of an earlier run of this script (e.g. the previous models on the
#   same data): its numbers are printed beside the new ones in the summary table.
# The reports' summary puts each dataset's tau / tau_1..3 next to the paper's Table II.
set -euo pipefail
cd "$(dirname "$0")/.."
DATA=${1:-data}; SPLIT=${2:-test}; OUT=${3:-reports/model_accuracy}; MODELS=${4:-assets/models}
PREFIX=${5:-X_}; PREVIOUS=${6:-}
tmp=$(mktemp -d)
for stride in 1 4; do
  for n in 2 3 4; do
    for kind in action context; do
      flag=""; ctx=""
      [ "$kind" = context ] && flag="--no-action"
      [ "$kind" = action ] && ctx="--context-checkpoint $MODELS/scn_n${n}_context.safetensors"
      .venv/bin/scn-mujoco model evaluate --agents "$n" --dataset "$DATA/${PREFIX}C${n}.h5" \
        --dataset "$DATA/${PREFIX}R${n}.h5" --checkpoint "$MODELS/scn_n${n}_${kind}.safetensors" \
        $flag $ctx --split "$SPLIT" --stride "$stride" --spread-windows 500 \
        --json "$tmp/s${stride}_n${n}_${kind}.json" --markdown "$tmp/s${stride}_n${n}_${kind}.md"
    done
  done
done
.venv/bin/python - "$tmp" "$OUT" "$DATA" "$SPLIT" "$MODELS" "$PREFIX" "$PREVIOUS" <<'PY'
import hashlib, json, sys
from pathlib import Path
tmp, out_path, data, split, models, prefix, previous = Path(sys.argv[1]), *sys.argv[2:]
cmd = f"bash scripts/model_accuracy.sh {data} {split} {out_path} {models} {prefix} {previous}"
out = {"command": cmd.rstrip(), "split": split, "models": {}, "protocols": {}}
# The paper's Table II (tau, tau_1, tau_2, tau_3), section V-D.
PAPER = {"X_C,2": (0.93, 0.93, 1.00, 1.00), "X_R,2": (0.99, 0.99, 1.00, 1.00),
         "X_C,3": (0.71, 0.77, 0.93, 0.98), "X_R,3": (0.78, 0.88, 0.89, 0.97),
         "X_C,4": (0.45, 0.62, 0.74, 0.88), "X_R,4": (0.56, 0.81, 0.78, 0.81)}
prev = json.loads(Path(previous).read_text()) if previous else None
md = ["# Topology predictor accuracy", "",
      f"Produced by `{out['command']}` (`scn-mujoco model evaluate` per model), split `{split}`.",
      "Greedy decoding; tau = all K = 3 tokens right. Table III columns: per-token accuracy of",
      "tau_1 among examples whose true tau_1 is that token; the prior baseline row is each",
      "token's frequency as tau_1; random guessing is 1/V. Per action model: mean log P of the",
      "true word, `info_gain_nats` (action model minus context model, same windows) and",
      "`entropy_spread_nats` (median over 500 seeded windows of max - min H over the planner's",
      "31 candidate actions).", ""]
for stride in (1, 4):
    proto = f"stride {stride}, inside"
    models_out = {}
    md += [f"# Window protocol: {proto}", ""]
    for n in (2, 3, 4):
        for kind in ("action", "context"):
            rep = json.loads((tmp / f"s{stride}_n{n}_{kind}.json").read_text())
            models_out[f"scn_n{n}_{kind}"] = rep
            title = "P(tau | M, a)" if kind == "action" else "P(tau | M) (evaluation model)"
            md += [f"## n = {n}, {title}: `{rep['checkpoint']}`", "",
                   (tmp / f"s{stride}_n{n}_{kind}.md").read_text().strip(), ""]
            if kind == "action":
                for name, r in rep["datasets"].items():
                    md.append(f"- {name}: mean log P(true tau | M, a) {r['mean_log_prob_nats']:.3f}"
                              f" nats, info_gain_nats {r.get('info_gain_nats', float('nan')):.3f},"
                              f" entropy_spread_nats {r.get('entropy_spread_nats', float('nan')):.3f}")
                md.append("")
    datasets = {name: r for n in (2, 3, 4)
                for name, r in models_out[f"scn_n{n}_action"]["datasets"].items()}
    if stride == 1:  # the project's protocol keeps today's top-level keys
        out["models"], out["datasets"] = models_out, datasets
    out["protocols"][proto] = {"models": models_out, "datasets": datasets}
def sha(path):
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:12]
summary = ["# Summary", "",
           "Action models P(tau | M, a); `prev` columns: " + (f"`{prev['command']}`" if prev else
           "none given") + ". info gain: action minus context model (nats); spread: median"
           " max - min H over the 31 candidate actions (nats).", ""]
for proto, body in out["protocols"].items():
    pd = prev["protocols"].get(proto, {}).get("datasets", {}) if prev else {}
    summary += [f"Window protocol: {proto}", "",
                "| dataset | N | tau | tau_1 | tau_2 | tau_3 | prev tau_1 | paper tau / tau_1 / tau_2"
                " / tau_3 | info gain (prev) | spread (prev) |",
                "|---|---:|---:|---:|---:|---:|---:|---|---:|---:|"]
    for name, r in body["datasets"].items():
        p = pd.get(name, {})
        pap = " / ".join(f"{v:.2f}" for v in PAPER.get(name, ()))
        f2 = lambda v: "-" if v is None else f"{v:.2f}"
        summary.append(
            f"| {name} | {r['n_examples']:,} | {r['tau']:.2f} | {r['tau1']:.2f} | {r['tau2']:.2f}"
            f" | {r['tau3']:.2f} | {f2(p.get('tau1'))} | {pap} | {r.get('info_gain_nats', float('nan')):.2f}"
            f" ({f2(p.get('info_gain_nats'))}) | {r.get('entropy_spread_nats', float('nan')):.2f}"
            f" ({f2(p.get('entropy_spread_nats'))}) |")
    summary.append("")
summary += ["Checkpoints (sha256, first 12 hex digits):", ""]
for n in (2, 3, 4):
    for kind in ("action", "context"):
        ck = out["models"][f"scn_n{n}_{kind}"]["checkpoint"]
        summary.append(f"- `{ck}` {sha(ck)}")
summary.append("")
md = md[:10] + summary + md[10:]
Path(out_path + ".json").write_text(json.dumps(out, indent=2) + "\n")
Path(out_path + ".md").write_text("\n".join(md) + "\n")
PY
rm -rf "$tmp"
echo "wrote $OUT.md and $OUT.json"
