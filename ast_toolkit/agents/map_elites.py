"""MAP-Elites with Gaussian mutation, through pyribs.

Source: Mouret and Clune (2015), *Illuminating search spaces by mapping elites*; a baseline of
the COM/MON study (Le Tolguenec et al., "Exploration-Driven Reinforcement Learning for Avionic System Fault Detection", ISSTA 2024). The archive keeps the best candidate of each behaviour cell
(:mod:`ast_toolkit.agents._ribs`); a ``ribs.emitters.GaussianEmitter`` mutates elites drawn from
it (from the origin while it is empty) with standard deviation ``sigma``.

Invalid episodes never enter the archive (see :mod:`ast_toolkit.agents._ribs`).
"""

from __future__ import annotations

from typing import ClassVar

from pydantic import Field
from ribs.emitters import GaussianEmitter

from ast_toolkit.agents._ribs import RibsAgent
from ast_toolkit.agents.base import AgentConfig, register


class MapElitesConfig(AgentConfig):
    population: int = Field(20, ge=1, le=100_000)
    """candidates per generation (the emitter's batch)"""
    sigma: float | None = Field(None, ge=0.0, le=10.0)
    """mutation standard deviation; None = the parameterisation's natural scale"""


@register
class MapElites(RibsAgent):
    name = "map_elites"
    Config = MapElitesConfig
    default_policy = "fourier"
    DEGENERATE: ClassVar[dict] = {"sigma": 0.0}

    def emitters(self, archive, seed):
        sigma = self.space.init_scale if self.config.sigma is None else self.config.sigma
        bounds = [(-1.0, 1.0)] * self.space.dim if self.space.bounded else None
        return [GaussianEmitter(archive, sigma=sigma, x0=[0.0] * self.space.dim, bounds=bounds,
                                batch_size=self.config.population, seed=seed)]
