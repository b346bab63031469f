"""Optional observation features: the braid word so far and the topology entropy.

* :class:`BraidFeature`: the braid word of every agent's path so far, projected on the
  observing agent's x-axis (its frame F_i; braidlab's convention, see
  :mod:`scn_mujoco.topology`), as its last ``length`` generators, 0-padded on the right. The
  word is recomputed from the whole history every step (cheap for the few hundred steps of an
  episode); at a step where two projections coincide (the braid is undefined there) the
  previous word is kept.
* :class:`EntropyFeature`: the Shannon entropy [nats] of the evaluation model's topology
  distribution P(tau | M_T^i) (the shipped context-only model ``scn_n{n}_context``; paper
  Fig. 10, :mod:`scn_mujoco.study.entropy`) on the context M_T^i: the last T_p positions of
  every agent in F_i, agent i first, the others in increasing index. Before T_p samples exist
  the context is padded with the start positions (the agents stood there at rest).
"""

from __future__ import annotations

import numpy as np

from scn_mujoco.errors import ConfigError
from scn_mujoco.topology import BraidExtractionError, agent_frame_angle, braid_from_positions


class BraidFeature:
    """The last ``length`` generators of agent ``agent``'s braid word so far, (length,) int64.

    Args:
        start, goal: the observing agent's start and destination (its frame), (2,) [m].
        length: L, generators kept.
    """

    def __init__(self, start: np.ndarray, goal: np.ndarray, length: int) -> None:
        self.angle = agent_frame_angle(start, goal)
        self.length = int(length)
        self._word: tuple[int, ...] = ()

    def __call__(self, history: np.ndarray) -> np.ndarray:
        """``history``: positions of every step so far, (k + 1, n, 2) [m]."""
        if history.shape[0] >= 2:
            try:
                self._word = braid_from_positions(history, angle=self.angle)
            except BraidExtractionError:
                pass  # coincident projections at this sample: keep the word so far
        out = np.zeros(self.length, np.int64)
        tail = self._word[-self.length:] if self.length else ()
        out[: len(tail)] = tail
        return out


class EntropyFeature:
    """Topology entropy of agent ``agent``'s context, (1,) float32 [nats].

    Args:
        n_agents: agents in the scene (a shipped context-only model exists for 2, 3, 4).
        checkpoint: a context-only checkpoint for ``n_agents`` (default: the shipped one).
    """

    def __init__(self, n_agents: int, checkpoint: str | None = None) -> None:
        from scn_mujoco.topology import topologies
        from scn_mujoco.training.checkpoint import default_checkpoint_path, load_checkpoint

        path = checkpoint if checkpoint is not None else default_checkpoint_path(
            n_agents, with_action=False)
        if checkpoint is None and not path.exists():
            raise ConfigError(f"no shipped context-only model for {n_agents} agents (entropy"
                              " needs n = 2, 3 or 4, or an entropy checkpoint)")
        self.model, _ = load_checkpoint(path, expect_n=n_agents, expect_action=False)
        self.T_p = int(self.model.config.T_p)
        self.words = topologies(n_agents, self.model.config.K)
        self.bound = float(np.log(len(self.words)))

    def __call__(self, history: np.ndarray, agent: int, start: np.ndarray,
                 goal: np.ndarray) -> np.ndarray:
        import torch

        from scn_mujoco.topology import to_agent_frame
        from scn_mujoco.training.features import build_inputs
        from scn_mujoco.training.model import entropy

        n = history.shape[1]
        idx = np.clip(np.arange(history.shape[0] - self.T_p, history.shape[0]), 0, None)
        order = np.array([agent] + [j for j in range(n) if j != agent])
        window = to_agent_frame(history[idx][:, order], start, goal)  # (T_p, n, 2)
        # One window is far too small for a thread pool (and on a busy machine threads spin).
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            probs = self.model.topology_distribution(build_inputs(window[None]), self.words)
        finally:
            torch.set_num_threads(threads)
        h = float(entropy(probs.astype(np.float64))[0])
        return np.array([min(max(h, 0.0), self.bound)], np.float32)
