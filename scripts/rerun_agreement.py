"""How far a re-simulation of the committed studies agrees with them, from two samples.npz.

    TAG=_regen bash scripts/run_study.sh --workers 2 --quiet     # re-simulate (about 10 min)
    python scripts/rerun_agreement.py reports/study_atrium reports/study_atrium_regen \
        reports/study_hallway reports/study_hallway_regen ... --md reports/study_rerun.md

Arguments come in pairs: a committed study folder, then the folder of the same study simulated
again (same arguments, same checkpoints: the script refuses a pair whose ``config.json`` differ
in a key both record). For every sample array of ``samples.npz``: the largest absolute
difference and the scenarios that differ beyond float32 noise (times to destination: any
difference, since they are whole control steps; entropies: more than 1e-4 nats, as the
evaluation model's float32 outputs differ in their last bits with the batch they are scored
in). And the verdicts: the committed samples under the report's current rules
(``scripts/censored_ttd.py``) against the re-simulation's own report. Nothing is chosen here.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np

from scn_mujoco.study.summaries import refuse, study_script

ENTROPY_NOISE = 1e-4  # [nats]


def _censored_rows(folder: Path) -> list[dict]:
    path = Path(__file__).resolve().parent / "censored_ttd.py"
    spec = importlib.util.spec_from_file_location("censored_ttd", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.study_rows(folder)


def _same_arguments(a: Path, b: Path) -> bool:
    """The two configs agree on every key both record (studies written before a key was added,
    e.g. the robots' sha256, lack it)."""
    x, y = (json.loads((f / "config.json").read_text()) for f in (a, b))
    return all(x[k] == y[k] for k in set(x) & set(y))


def compare(committed: Path, rerun: Path) -> dict:
    """Differences of the two studies' samples and verdicts."""
    if not _same_arguments(committed, rerun):
        refuse(f"{committed} and {rerun} were not made with the same arguments")
    a, b = np.load(committed / "samples.npz"), np.load(rerun / "samples.npz")
    if sorted(a.files) != sorted(b.files):
        refuse(f"{committed} and {rerun} hold other samples")
    arrays = []
    for key in sorted(a.files):
        x, y = a[key].astype(float), b[key].astype(float)
        both_nan = np.isnan(x) & np.isnan(y)
        diff = np.where(both_nan, 0.0, np.abs(x - y))
        diff = np.where(np.isnan(diff), np.inf, diff)  # NaN on one side only: arrival differs
        limit = 0.0 if key.endswith("/ttd") else ENTROPY_NOISE
        rows = int((diff.reshape(len(diff), -1) > limit).any(axis=1).sum())
        arrays.append({"key": key, "max_diff": float(diff.max()) if diff.size else 0.0,
                       "scenarios": int(len(diff)), "differing": rows})
    report = json.loads((rerun / "report.json").read_text())
    verdicts = []
    for r in _censored_rows(committed):
        claims = report["cells"][r["arrival"]][r["n"]]["claims"][r["planner"]]
        verdicts.append({"arrival": r["arrival"], "n": r["n"], "planner": r["planner"],
                         "ttd": (r["ttd_now"], claims["ttd"]["verdict"]),
                         "entropy": (r["entropy_now"], claims["entropy"]["verdict"])})
    return {"committed": str(committed), "rerun": str(rerun), "arrays": arrays,
            "verdicts": verdicts}


def markdown(results: list[dict], argv: list[str]) -> str:
    lines = ["# The committed studies simulated again", "",
             f"Produced by `python scripts/rerun_agreement.py {' '.join(argv)}` (the method is in"
             " the script's docstring). Sample arrays that differ beyond float32 noise (TTD: any"
             f" difference; entropy: more than {ENTROPY_NOISE:g} nats), with the scenarios that"
             " do, and the verdicts (committed samples under the current rules -> the"
             " re-simulation's report).", ""]
    changed = total = 0
    for res in results:
        lines += [f"## {res['committed']} against {res['rerun']}", ""]
        differing = [x for x in res["arrays"] if x["differing"]]
        same = len(res["arrays"]) - len(differing)
        lines.append(f"{same} of {len(res['arrays'])} sample arrays agree within the noise"
                     f" (largest difference over all:"
                     f" {max(x['max_diff'] for x in res['arrays']):.3g}).")
        if differing:
            lines += ["", "| samples | scenarios differing | largest difference |",
                      "|---|---|---|"]
            lines += [f"| {x['key']} | {x['differing']} of {x['scenarios']} |"
                      f" {x['max_diff']:.3g} |" for x in differing]
        moved = [v for v in res["verdicts"] for k in ("ttd", "entropy") if v[k][0] != v[k][1]]
        total += 2 * len(res["verdicts"])
        changed += sum(v[k][0] != v[k][1] for v in res["verdicts"] for k in ("ttd", "entropy"))
        lines += ["", f"Verdicts that differ: {len(moved)} of {2 * len(res['verdicts'])}"
                  + ("" if not moved else ": " + "; ".join(
                      f"{v['arrival']} n={v['n']} {v['planner']} TTD {v['ttd'][0]} ->"
                      f" {v['ttd'][1]}, entropy {v['entropy'][0]} -> {v['entropy'][1]}"
                      for v in moved)), ""]
    lines += [f"All studies: {changed} of {total} verdicts differ.", ""]
    return "\n".join(lines)


def _table(folders: list[Path], shown: list[str]) -> str:
    if len(folders) % 2:
        refuse("give the folders in pairs (committed, re-simulated)")
    pairs = list(zip(folders[::2], folders[1::2], strict=True))
    return markdown([compare(a, b) for a, b in pairs], shown)


def main(argv: list[str] | None = None) -> int:
    return study_script(__doc__, argv, _table,
                        help_folders="pairs: committed study folder, re-simulated folder")


if __name__ == "__main__":
    raise SystemExit(main())
