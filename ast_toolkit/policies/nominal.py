"""The nominal policy: no adversary input, both lanes sampling at the same instant."""

from __future__ import annotations

import numpy as np

from ast_toolkit.policies.base import Policy


class ConstantPolicy(Policy):
    """The same action every frame; ``ConstantPolicy(0, -1)`` is the nominal run (no input, no delay)."""

    kind = "constant_action"

    def __init__(self, u: float = 0.0, delay: float = -1.0):
        self.action = np.array([u, delay], dtype=np.float64)

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self.action


#: The nominal episode: the operator alone, both lanes sampling at the same instant.
NOMINAL = ConstantPolicy(0.0, -1.0)
