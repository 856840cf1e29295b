"""What an adversary is to the simulator: a policy from observations to actions.

A policy sees the scaled observation of :mod:`ast_toolkit.sim.core` (see ``OBSERVATION``) once per
frame and returns an action in [-1, 1]^2: ``u`` (the pitch-rate set-point) and the MON sampling
delay. :meth:`Policy.reset` is called at the start of each episode with a generator seeded from the
episode seed, so a stochastic policy is reproducible.
"""

from __future__ import annotations

import numpy as np


class Policy:
    """Base class: override :meth:`act`; override :meth:`reset` for per-episode state."""

    def reset(self, rng: np.random.Generator) -> None:  # noqa: B027  (optional hook)
        """Start an episode; ``rng`` is this episode's generator."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        """(obs_dim,) scaled observation -> (2,) action in [-1, 1]."""
        raise NotImplementedError


class ConstantPolicy(Policy):
    """The same action every frame; ``ConstantPolicy(0, -1)`` is the nominal run (no input, no delay)."""

    def __init__(self, u: float = 0.0, delay: float = -1.0):
        self.action = np.array([u, delay], dtype=np.float64)

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self.action


#: The nominal episode: the operator alone, both lanes sampling at the same instant.
NOMINAL = ConstantPolicy(0.0, -1.0)
