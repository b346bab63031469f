"""Paired comparison of the SCN condition between two study folders run on the same scenarios.

For 1SCNv(n-1)SF (``samples.npz`` key ``RULE/nN/agent:scn``) of two ``evaluate`` folders with
the same arena, seed and scenarios but different checkpoints: the crowd's time to destination
and its entropy over the pre-registered window, B minus A, with the study's own tests
(:func:`scn_mujoco.study.stats.ttd_comparison` and ``entropy_comparison``: per-scenario means,
bootstrap interval, Wilcoxon p).

Usage: python scripts/compare_study_arms.py DIR_A DIR_B [RULE] [N]   (markdown on stdout)
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from scn_mujoco.study.stats import entropy_comparison, ttd_comparison


def _line(what: str, r: dict, unit: str) -> str:
    lo, hi = r["ci95"]
    return (f"- {what}: {r['mean_diff']:+.3f} {unit} [{lo:+.3f}, {hi:+.3f}], Wilcoxon p = "
            f"{r['p_wilcoxon']:.2g} ({r['n_pairs']} scenarios; mean B {r['mean_a']:.3f}, A "
            f"{r['mean_b']:.3f})")


def main(a_dir: str, b_dir: str, rule: str = "stay", n: str = "4") -> None:
    ca, cb = (json.loads((Path(d) / "config.json").read_text()) for d in (a_dir, b_dir))
    for key in ("arena", "seed", "scenarios", "max_steps", "variation", "crowd"):
        if ca.get(key) != cb.get(key):
            sys.exit(f"{a_dir} and {b_dir} differ in {key}: {ca.get(key)!r} vs {cb.get(key)!r}")
    sa, sb = np.load(Path(a_dir) / "samples.npz"), np.load(Path(b_dir) / "samples.npz")
    k = f"{rule}/n{n}/agent:scn"
    # paired_tests reports a - b: pass B first so that the difference reads B minus A.
    ttd = ttd_comparison(sb[f"{k}/ttd"], sa[f"{k}/ttd"])
    ent = entropy_comparison(sb[f"{k}/entropy"], sa[f"{k}/entropy"])["window"]
    print(f"`{b_dir}` minus `{a_dir}`, rule {rule}, n = {n}, 1SCNv{int(n) - 1}SF:")
    print(_line("crowd time to destination", ttd, "s"))
    print(_line(f"crowd entropy, steps {ent['steps'][0]}-{ent['steps'][1]}", ent, "nats"))


if __name__ == "__main__":
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    main(*sys.argv[1:])
