"""CMA-ME: covariance matrix adaptation MAP-Elites, through pyribs.

Source: Fontaine et al. (2020), *Covariance Matrix Adaptation for the Rapid Illumination of
Behavior Space*; a baseline of the COM/MON study (Le Tolguenec et al., "Exploration-Driven Reinforcement Learning for Avionic System Fault Detection", ISSTA 2024). ``emitters`` improvement-ranking CMA-ES emitters
(``ribs.emitters.EvolutionStrategyEmitter``, ranker ``2imp``, restarting when they stop
improving the archive) fill the behaviour grid of :mod:`ast_toolkit.agents._ribs`.

Invalid episodes never enter the archive (see :mod:`ast_toolkit.agents._ribs`).
"""

from __future__ import annotations

from typing import ClassVar

from pydantic import Field
from ribs.emitters import EvolutionStrategyEmitter

from ast_toolkit.agents._ribs import RibsAgent
from ast_toolkit.agents.base import AgentConfig, register


class CMAMEConfig(AgentConfig):
    emitters: int = Field(2, ge=1, le=100)
    """CMA-ES emitters"""
    batch: int = Field(10, ge=2, le=100_000)
    """candidates per emitter per generation"""
    sigma: float | None = Field(None, gt=0.0, le=10.0)
    """initial step size of each emitter; None = the parameterisation's natural scale"""


@register
class CMAME(RibsAgent):
    name = "cma_me"
    Config = CMAMEConfig
    default_policy = "fourier"
    DEGENERATE: ClassVar[dict | None] = None  # pyribs' CMA-ES needs sigma0 > 0: no zero-step setting

    def emitters(self, archive, seed):
        sigma = self.space.init_scale if self.config.sigma is None else self.config.sigma
        bounds = [(-1.0, 1.0)] * self.space.dim if self.space.bounded else None
        return [
            EvolutionStrategyEmitter(archive, x0=[0.0] * self.space.dim, sigma0=sigma, ranker="2imp",
                                     bounds=bounds, batch_size=self.config.batch, seed=seed + i)
            for i in range(self.config.emitters)
        ]
