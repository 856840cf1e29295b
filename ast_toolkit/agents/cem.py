"""The cross-entropy method with a diagonal Gaussian.

Source: the policy-search lecture ("Cross-Entropy Method", Algorithm 4; Rubinstein 1999; Botev et
al. 2013). Each generation samples ``theta_1..n ~ N(mu, diag(sigma^2))``, keeps the ``m`` elites
with the highest fitness and moves the distribution to their maximum-likelihood Gaussian::

    mu*        = 1/m  sum_j theta_hat_j
    sigma*_i^2 = 1/m  sum_j (theta_hat_j,i - mu*_i)^2

``extra_std`` is added to the standard deviation after each update (a common guard against the
distribution collapsing before it finds anything; 0 gives the lecture's update exactly).

Invalid episodes (``Result.valid`` False) are ranked with the campaign's penalty fitness, the
generation's worst valid fitness (tied with the worst valid candidate: elites only when fewer valid
candidates than elites remain).
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from pydantic import Field

from ast_toolkit.agents.base import Agent, AgentConfig, Candidate, Result, register


class CEMConfig(AgentConfig):
    population: int = Field(20, ge=2, le=100_000)
    """samples per generation, n"""
    elite_frac: float = Field(0.2, gt=0.0, le=1.0)
    """share of the samples kept as elites (m = max(1, round(elite_frac * n)))"""
    sigma: float | None = Field(None, ge=0.0, le=10.0)
    """initial standard deviation; None = the parameterisation's natural scale"""
    extra_std: float = Field(0.02, ge=0.0, le=10.0)
    """added to every standard deviation after the update"""


@register
class CEM(Agent):
    name = "cem"
    Config = CEMConfig
    default_policy = "fourier"
    DEGENERATE: ClassVar[dict] = {"sigma": 0.0, "extra_std": 0.0}

    def __init__(self, params, space, rng):
        super().__init__(params, space, rng)
        sigma = space.init_scale if self.config.sigma is None else self.config.sigma
        self.mean = np.zeros(space.dim)
        self.std = np.full(space.dim, float(sigma))

    def center(self) -> np.ndarray:
        return self.mean

    def _ask(self) -> list[Candidate]:
        thetas = self.mean + self.std * self.rng.standard_normal((self.config.population, self.space.dim))
        if self.space.bounded:
            thetas = np.clip(thetas, -1.0, 1.0)
        return [Candidate(t) for t in thetas]

    def _tell(self, asked: list[Candidate], results: list[Result], fitness: np.ndarray) -> dict[str, float]:
        m = max(1, round(self.config.elite_frac * len(asked)))
        elite = np.argsort(-fitness, kind="stable")[:m]
        x = np.stack([asked[i].theta for i in elite])
        self.mean = x.mean(axis=0)
        self.std = np.sqrt(((x - self.mean) ** 2).mean(axis=0)) + self.config.extra_std
        return {"cem/elite_fitness": float(fitness[elite].mean()), "cem/mean_std": float(self.std.mean())}

    def _state(self) -> dict:
        return {"mean": self.mean, "std": self.std}

    def _load(self, state: dict) -> None:
        self.mean = np.asarray(state["mean"], dtype=np.float64)
        self.std = np.asarray(state["std"], dtype=np.float64)
