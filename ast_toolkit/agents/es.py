"""A plain evolution strategy with mirrored sampling and population-normalised fitness.

Source: Salimans et al. (2017), *Evolution Strategies as a Scalable Alternative to Reinforcement
Learning*; the base of Curiosity-ES (Le Tolguenec et al., "Curiosity Creates Diversity in Policy Search", ACM TELO 2023). Each generation samples n/2 directions
epsilon_i ~ N(0, I), rolls out theta +- sigma epsilon_i, normalises the fitness across the
population (z-scores, :func:`zscore`) and steps::

    theta <- theta + lr / (n sigma) sum_i z(f_i) epsilon_i

Subclasses change only the fitness the update sees (:meth:`ES.shaped_fitness`): Curiosity-ES
mixes in a curiosity return, NS-ES replaces it with novelty.

Invalid episodes (``Result.valid`` False) are ranked with the campaign's penalty fitness, the
generation's worst valid fitness.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from pydantic import Field

from ast_toolkit.agents.base import Agent, AgentConfig, Candidate, Result, register


def zscore(x: np.ndarray) -> np.ndarray:
    """(x - mean) / std across the population; zeros when every value is the same."""
    std = float(x.std())
    return np.zeros_like(x) if std == 0.0 else (x - x.mean()) / std


class ESConfig(AgentConfig):
    population: int = Field(28, ge=2, le=100_000)
    """candidates per generation (rounded up to an even number: mirrored pairs)"""
    sigma: float | None = Field(None, ge=0.0, le=10.0)
    """perturbation scale; None = the parameterisation's natural scale (0.1 for fourier, 0.3 for
    mlp). The authors' 0.05 is for networks whose weights live at that scale; here it perturbs
    the fourier signals by half their natural scale and the ES barely leaves the nominal flight."""
    learning_rate: float | None = Field(None, ge=0.0, le=10.0)
    """lr; None = sigma / 5, the authors' ratio (0.01 for sigma 0.05), so the step in theta per
    generation does not depend on the scale"""


@register
class ES(Agent):
    name = "es"
    Config = ESConfig
    default_policy = "mlp"
    DEGENERATE: ClassVar[dict] = {"sigma": 0.0}

    def __init__(self, params, space, rng):
        super().__init__(params, space, rng)
        c = self.config
        self.sigma = space.init_scale if c.sigma is None else c.sigma
        self.lr = self.sigma / 5.0 if c.learning_rate is None else c.learning_rate
        self.theta = np.zeros(space.dim)
        self.pairs = (self.config.population + 1) // 2
        self.eps: np.ndarray | None = None

    def center(self) -> np.ndarray:
        return self.theta

    def _ask(self) -> list[Candidate]:
        self.eps = self.rng.standard_normal((self.pairs, self.space.dim))
        s = self.sigma
        out = []
        for e in self.eps:
            out += [Candidate(self.theta + s * e), Candidate(self.theta - s * e)]
        return out

    def shaped_fitness(self, asked: list[Candidate], results: list[Result], fitness: np.ndarray) -> tuple[
            np.ndarray, dict[str, float]]:
        """The population-normalised fitness the update uses, and metrics about it."""
        return zscore(fitness), {}

    def _tell(self, asked: list[Candidate], results: list[Result], fitness: np.ndarray) -> dict[str, float]:
        shaped, metrics = self.shaped_fitness(asked, results, fitness)
        if self.sigma > 0.0:
            signed = shaped[0::2] - shaped[1::2]  # mirrored pairs: f(+eps) - f(-eps)
            self.theta = self.theta + self.lr / (len(asked) * self.sigma) * (signed @ self.eps)
        self.eps = None
        metrics["es/theta_norm"] = float(np.linalg.norm(self.theta))
        return metrics

    def _state(self) -> dict:
        return {"theta": self.theta}

    def _load(self, state: dict) -> None:
        self.theta = np.asarray(state["theta"], dtype=np.float64)
