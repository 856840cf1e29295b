"""Grid search: every point of a regular lattice over a bounded, low-dimensional parameterisation.

Source: the policy-search lecture ("Grid Search": discretise each bounded parameter and evaluate;
Bergstra and Bengio 2012). Only sensible for a handful of parameters (the lattice has
``points ** dim`` nodes): it runs over the three-number ``tone`` signal (amplitude, frequency,
delay) by default. The lattice is visited in lexicographic order, ``population`` nodes per
generation, and the attacker is done when every node has been evaluated.

Invalid episodes (``Result.valid`` False) are never the best point; they keep the campaign's
penalty fitness (the generation's worst valid fitness) in the metrics.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from pydantic import Field

from ast_toolkit.agents.base import Agent, AgentConfig, AgentError, Candidate, Result, register


class GridConfig(AgentConfig):
    points: int = Field(7, ge=1, le=1000)
    """lattice nodes per parameter, from -1 to 1 (1 = the centre only)"""
    population: int = Field(10, ge=1, le=100_000)
    """nodes per generation"""


@register
class GridSearch(Agent):
    name = "grid"
    Config = GridConfig
    default_policy = "tone"
    needs_bounded = True
    DEGENERATE: ClassVar[dict] = {"points": 1}

    def __init__(self, params, space, rng):
        super().__init__(params, space, rng)
        self.total = self.config.points**space.dim
        if self.total > 10_000_000:
            raise AgentError(
                f"attacker 'grid': {self.config.points}^{space.dim} = {self.total} nodes is too many; "
                "lower campaign.params.points or use a smaller parameterisation"
            )
        self.axis = np.linspace(-1.0, 1.0, self.config.points) if self.config.points > 1 else np.zeros(1)
        self.next = 0

    def center(self) -> np.ndarray:
        return np.zeros(self.space.dim)

    def node(self, index: int) -> np.ndarray:
        """The lattice node number ``index`` (lexicographic, last parameter fastest)."""
        p, out = self.config.points, np.empty(self.space.dim)
        for j in range(self.space.dim - 1, -1, -1):
            index, r = divmod(index, p)
            out[j] = self.axis[r]
        return out

    @property
    def done(self) -> bool:
        return self.next >= self.total

    def _ask(self) -> list[Candidate]:
        stop = min(self.total, self.next + self.config.population)
        if self.next >= stop:
            raise AgentError("attacker 'grid': every node has been evaluated (check .done before ask)")
        out = [Candidate(self.node(i)) for i in range(self.next, stop)]
        return out

    def _tell(self, asked: list[Candidate], results: list[Result], fitness: np.ndarray) -> dict[str, float]:
        self.next += len(asked)
        return {"grid/evaluated_share": self.next / self.total}

    def _state(self) -> dict:
        return {"next": self.next}

    def _load(self, state: dict) -> None:
        self.next = int(state["next"])
