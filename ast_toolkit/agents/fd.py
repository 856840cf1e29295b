"""Finite differences: central-difference gradient ascent on the parameters.

Source: the policy-search lecture ("Finite-Differences"; Kohl and Stone 2004). Each step
evaluates ``theta +- epsilon e_j`` for every coordinate j (2n evaluations) and moves along::

    Delta_j = (J(theta + epsilon e_j) - J(theta - epsilon e_j)) / (2 epsilon)
    theta  <- theta + alpha Delta

With ``normalize`` the step is ``alpha Delta / |Delta|`` instead (a fixed step length, which
suits an objective whose scale is unknown). It wants few parameters: the ``fourier`` signal by
default (18 with 4 harmonics, 36 rollouts per step).

Invalid episodes (``Result.valid`` False) enter the differences with the campaign's penalty
fitness, the generation's worst valid fitness.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from pydantic import Field

from ast_toolkit.agents.base import Agent, AgentConfig, Candidate, Result, register


class FDConfig(AgentConfig):
    epsilon: float = Field(0.1, ge=0.0, le=10.0)
    """perturbation of each coordinate"""
    learning_rate: float = Field(0.2, ge=0.0, le=10.0)
    """alpha"""
    normalize: bool = True
    """step alpha along the unit gradient direction instead of alpha times the gradient"""
    init_sigma: float = Field(0.0, ge=0.0, le=10.0)
    """the starting point: 0 = the origin, else drawn from N(0, init_sigma^2)"""


@register
class FiniteDifferences(Agent):
    name = "fd"
    Config = FDConfig
    default_policy = "fourier"
    DEGENERATE: ClassVar[dict] = {"epsilon": 0.0}

    def __init__(self, params, space, rng):
        super().__init__(params, space, rng)
        self.theta = self.config.init_sigma * self.rng.standard_normal(space.dim)

    def center(self) -> np.ndarray:
        return self.theta

    def _ask(self) -> list[Candidate]:
        eps, out = self.config.epsilon, []
        for j in range(self.space.dim):
            for sign in (1.0, -1.0):
                t = self.theta.copy()
                t[j] += sign * eps
                out.append(Candidate(np.clip(t, -1.0, 1.0) if self.space.bounded else t))
        return out

    def _tell(self, asked: list[Candidate], results: list[Result], fitness: np.ndarray) -> dict[str, float]:
        c = self.config
        pairs = fitness.reshape(self.space.dim, 2)
        grad = np.zeros(self.space.dim) if c.epsilon == 0.0 else (pairs[:, 0] - pairs[:, 1]) / (2.0 * c.epsilon)
        norm = float(np.linalg.norm(grad))
        step = c.learning_rate * (grad / norm if c.normalize and norm > 0.0 else grad)
        self.theta = self.theta + step
        if self.space.bounded:
            self.theta = np.clip(self.theta, -1.0, 1.0)
        return {"fd/grad_norm": norm, "fd/step_norm": float(np.linalg.norm(step))}

    def _state(self) -> dict:
        return {"theta": self.theta}

    def _load(self, state: dict) -> None:
        self.theta = np.asarray(state["theta"], dtype=np.float64)
