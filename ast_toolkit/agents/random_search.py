"""Random search: sample candidates independently, keep the best.

Source: the policy-search lecture ("Random Search"; Bergstra and Bengio 2012, *Random Search for
Hyper-Parameter Optimization*). The baseline every user compares against first: it does not learn,
so whatever it finds within a budget is what the model gives away to chance.

Invalid episodes (``Result.valid`` False) are never the best candidate; they keep the
campaign's penalty fitness (the generation's worst valid fitness) in the metrics.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from pydantic import Field

from ast_toolkit.agents.base import Agent, AgentConfig, Candidate, Result, register


class RandomSearchConfig(AgentConfig):
    population: int = Field(10, ge=1, le=100_000)
    """candidates per generation"""
    sigma: float | None = Field(None, ge=0.0, le=10.0)
    """std of theta ~ N(0, sigma^2); None = the parameterisation's natural scale. A bounded
    parameterisation is sampled uniformly in [-1, 1]^dim instead (sigma = 0 gives its centre)."""


@register
class RandomSearch(Agent):
    name = "random"
    Config = RandomSearchConfig
    default_policy = "mlp"
    DEGENERATE: ClassVar[dict] = {"sigma": 0.0}

    def center(self) -> np.ndarray:
        return np.zeros(self.space.dim)

    def _ask(self) -> list[Candidate]:
        c, n, dim = self.config, self.config.population, self.space.dim
        if self.space.bounded and c.sigma is None:
            thetas = self.rng.uniform(-1.0, 1.0, size=(n, dim))
        else:
            sigma = self.space.init_scale if c.sigma is None else c.sigma
            thetas = sigma * self.rng.standard_normal((n, dim))
            if self.space.bounded:
                thetas = np.clip(thetas, -1.0, 1.0)
        return [Candidate(t) for t in thetas]

    def _tell(self, asked: list[Candidate], results: list[Result], fitness: np.ndarray) -> dict[str, float]:
        return {}
