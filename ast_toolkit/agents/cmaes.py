"""CMA-ES through pycma (``cma.CMAEvolutionStrategy``), not rewritten.

Source: the policy-search lecture ("Covariance Matrix Adaptation"; Hansen, *The CMA Evolution
Strategy: A Comparing Review*). pycma minimises, so it is told ``-fitness``.

pycma draws its samples from numpy's global generator, which it seeds at construction. This
wrapper gives each instance its own global-generator state (restored before and saved after every
pycma call), so two campaigns in one process do not disturb each other. The checkpoint is the
seed and the history of (solutions, fitness) per generation: loading replays it into a fresh
strategy, which reaches exactly the same state, without pickling anything (the history only grows:
the campaign keeps it in its append-only history file, not in every checkpoint).

Invalid episodes (``Result.valid`` False) are told with the campaign's penalty, the generation's
worst valid fitness, so pycma ranks them with the worst (it must rank every sample it drew).
"""

from __future__ import annotations

import warnings
from contextlib import contextmanager
from typing import ClassVar

import numpy as np
from pydantic import Field

from ast_toolkit.agents.base import Agent, AgentConfig, Candidate, Result, register

with warnings.catch_warnings():
    warnings.simplefilter("ignore")  # pycma warns when matplotlib (its plotting) is not installed
    import cma


class CMAESConfig(AgentConfig):
    population: int | None = Field(None, ge=2, le=100_000)
    """samples per generation; None = pycma's default, 4 + floor(3 ln dim)"""
    sigma: float | None = Field(None, ge=0.0, le=10.0)
    """initial step size; None = the parameterisation's natural scale; 0 = no search (the mean only)"""


@register
class CMAES(Agent):
    name = "cmaes"
    Config = CMAESConfig
    default_policy = "fourier"
    DEGENERATE: ClassVar[dict] = {"sigma": 0.0}
    append_only = ("history",)

    def __init__(self, params, space, rng):
        super().__init__(params, space, rng)
        self.sigma0 = space.init_scale if self.config.sigma is None else self.config.sigma
        self.seed = int(self.rng.integers(1, 2**31 - 1))
        self.history: list[tuple[list, list]] = []
        self._new_strategy()

    def _new_strategy(self) -> None:
        self.popsize = self.config.population or 4 + int(3 * np.log(self.space.dim))
        if self.sigma0 == 0.0:
            self.es = None
            return
        opts = {"popsize": self.popsize, "seed": self.seed, "verbose": -9}
        if self.space.bounded:
            opts["bounds"] = [-1.0, 1.0]
        saved = np.random.get_state()
        try:
            self.es = cma.CMAEvolutionStrategy(np.zeros(self.space.dim), self.sigma0, opts)
            self._np_state = np.random.get_state()
        finally:
            np.random.set_state(saved)

    @contextmanager
    def _own_global_rng(self):
        saved = np.random.get_state()
        np.random.set_state(self._np_state)
        try:
            yield
        finally:
            self._np_state = np.random.get_state()
            np.random.set_state(saved)

    def center(self) -> np.ndarray:
        return np.zeros(self.space.dim) if self.es is None else np.asarray(self.es.mean, dtype=np.float64)

    def _ask(self) -> list[Candidate]:
        if self.es is None:
            return [Candidate(np.zeros(self.space.dim)) for _ in range(self.popsize)]
        with self._own_global_rng():
            xs = self.es.ask()
        return [Candidate(np.asarray(x, dtype=np.float64)) for x in xs]

    def _tell(self, asked: list[Candidate], results: list[Result], fitness: np.ndarray) -> dict[str, float]:
        if self.es is None:
            return {}
        xs = [c.theta for c in asked]
        with self._own_global_rng():
            self.es.tell(xs, (-fitness).tolist())
        self.history.append(([x.tolist() for x in xs], fitness.tolist()))
        return {"cmaes/sigma": float(self.es.sigma)}

    def _state(self) -> dict:
        return {"seed": self.seed, "history": self.history}

    def _load(self, state: dict) -> None:
        self.seed = int(state["seed"])
        self._new_strategy()
        self.history = []
        for xs, fit in state["history"]:
            if self.es is None:
                break
            with self._own_global_rng():
                self.es.ask()
                self.es.tell([np.asarray(x, dtype=np.float64) for x in xs], [-f for f in fit])
            self.history.append((xs, fit))
