"""Where the action's information gain comes from: binned by how far the action leaves a
constant-velocity extrapolation of the context.

Hypothesis under test (issue 11): in social-force data the planning agent's action a_T (its own
path over T+1..T+T_f) is nearly a function of the context M_T, so I(tau; a | M) is small on
average, however good the model. If that is so, the per-window gain
log P(tau | M, a) - log P(tau | M) should be small where the action is what the context
predicts and grow with the action's deviation from that prediction.

Deviation of a window: the distance [m] between the action's last waypoint and the agent's
position extrapolated at constant velocity from the last context step,
x_T + T_f (x_T - x_{T-1}); and the heading change [deg] between the action's displacement
and the last context step's. Windows are split into deciles of the distance.

Usage: python scripts/info_gain_by_deviation.py DATASET N ACTION_CKPT CONTEXT_CKPT [SPLIT]
Prints a markdown table (mean gain per decile, nats) and the overall mean; for a dataset made
with ``dataset generate --explore P``, also the mean gain on its explored windows (actions drawn
independently of the context) and on the others.
"""

from __future__ import annotations

import sys

import numpy as np

from scn_mujoco.training.checkpoint import load_checkpoint
from scn_mujoco.training.dataset import open_dataset
from scn_mujoco.training.features import POSITION_SCALE


def per_window_gain(action_model, context_model, inputs: np.ndarray, tokens: np.ndarray,
                    T_p: int, batch: int = 50_000) -> np.ndarray:
    """(N,) log P(tau | M, a) - log P(tau | M) [nats] per window."""
    out = np.empty(len(inputs))
    for s in range(0, len(inputs), batch):
        x, t = inputs[s : s + batch], tokens[s : s + batch]
        out[s : s + batch] = (action_model.log_prob(x, t).astype(np.float64)
                              - context_model.log_prob(x[:, :T_p], t).astype(np.float64))
    return out


def deviations(inputs: np.ndarray, T_p: int) -> tuple[np.ndarray, np.ndarray]:
    """(distance [m], heading change [deg]) of each window's action from constant velocity."""
    own = inputs[:, :, 0:2].astype(np.float64) * POSITION_SCALE  # planning agent, (N, T, 2)
    x_T, v = own[:, T_p - 1], own[:, T_p - 1] - own[:, T_p - 2]
    T_f = own.shape[1] - T_p
    end = own[:, -1]
    dist = np.linalg.norm(end - (x_T + T_f * v), axis=1)
    d = end - x_T
    ang = np.degrees(np.abs(np.angle((d[:, 0] + 1j * d[:, 1]) * np.conj(v[:, 0] + 1j * v[:, 1]))))
    return dist, ang


def main(argv: list[str]) -> None:
    path, n, action_path, context_path = argv[:4]
    split = argv[4] if len(argv) > 4 else "test"
    action_model, _ = load_checkpoint(action_path, expect_n=int(n), expect_action=True)
    context_model, _ = load_checkpoint(context_path, expect_n=int(n), expect_action=False)
    with open_dataset(path) as ds:
        ex = ds.examples(split, with_action=True)
        name = ds.name
        explored = ds.explored(ex)
    T_p = action_model.config.T_p
    gain = per_window_gain(action_model, context_model, ex.inputs, ex.tokens, T_p)
    dist, ang = deviations(ex.inputs, T_p)
    edges = np.quantile(dist, np.linspace(0, 1, 11))
    print(f"# Information gain by the action's deviation from constant velocity: {name}\n")
    print(f"Produced by `python scripts/info_gain_by_deviation.py {' '.join(argv)}`; "
          f"{len(ex):,} windows ({split} split, stride 1, inside).\n")
    print("| decile | deviation [m] | median heading change [deg] | mean gain [nats] |")
    print("|---:|---|---:|---:|")
    which = np.clip(np.searchsorted(edges, dist, side="right") - 1, 0, 9)
    for q in range(10):
        m = which == q
        print(f"| {q + 1} | {edges[q]:.3f}-{edges[q + 1]:.3f} | {np.median(ang[m]):.1f} | "
              f"{gain[m].mean():.3f} |")
    print(f"\nAll windows: mean gain {gain.mean():.3f} nats; median deviation "
          f"{np.median(dist):.3f} m, median heading change {np.median(ang):.1f} deg.")
    if explored.any():  # a dataset made with --explore
        for label, m in (("explored (counterfactual action)", explored),
                         ("social-force", ~explored)):
            print(f"{label} windows: {int(m.sum()):,}, mean gain {gain[m].mean():.3f} nats, "
                  f"median deviation {np.median(dist[m]):.3f} m, median heading change "
                  f"{np.median(ang[m]):.1f} deg.")


if __name__ == "__main__":
    if len(sys.argv) < 5:
        sys.exit(__doc__)
    main(sys.argv[1:])
