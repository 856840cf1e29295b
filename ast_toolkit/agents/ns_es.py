"""NS-ES: an evolution strategy that climbs novelty instead of fitness.

Source: Conti et al. (2018), *Improving Exploration in Evolution Strategies for Deep Reinforcement
Learning via a Population of Novelty-Seeking Agents*; a baseline of the COM/MON study
(Le Tolguenec et al., "Exploration-Driven Reinforcement Learning for Avionic System Fault Detection", ISSTA 2024). The novelty
of a candidate is the mean distance from its behaviour descriptor (:mod:`ast_toolkit.measures.behaviour`)
to its ``k`` nearest neighbours in an archive of the descriptors seen in earlier generations; the
ES update of :mod:`ast_toolkit.agents.es` uses z(novelty) as its fitness. After each generation
the candidates' descriptors join the archive. (One novelty-seeking agent; the paper's
meta-population of M agents is M independent campaigns here.)

Invalid episodes (``Result.valid`` False) have no descriptor: they never join the archive, and
their novelty is the generation's lowest valid novelty (0 when none is valid), so the update ranks
them with the least novel. The archive only grows: checkpoints keep it in the campaign's
append-only history file.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from pydantic import Field

from ast_toolkit.agents.base import Candidate, Result, register
from ast_toolkit.agents.es import ES, ESConfig, zscore
from ast_toolkit.measures.behaviour import DESCRIPTORS


def novelty(points: np.ndarray, archive: np.ndarray, k: int) -> np.ndarray:
    """Mean distance of each row of ``points`` (n, d) to its k nearest rows of ``archive`` (m, d)."""
    if len(archive) == 0:
        return np.zeros(len(points))
    dist = np.linalg.norm(points[:, None, :] - archive[None, :, :], axis=2)
    k = min(k, archive.shape[0])
    return np.sort(dist, axis=1)[:, :k].mean(axis=1)


class NSESConfig(ESConfig):
    k: int = Field(10, ge=1, le=10_000)
    """nearest neighbours in the novelty measure"""


@register
class NSES(ES):
    name = "ns_es"
    Config = NSESConfig
    default_policy = "mlp"
    DEGENERATE: ClassVar[dict] = {"sigma": 0.0}
    append_only = ("archive",)

    def __init__(self, params, space, rng):
        super().__init__(params, space, rng)
        self.archive = np.zeros((0, len(DESCRIPTORS)))

    def shaped_fitness(self, asked: list[Candidate], results: list[Result], fitness: np.ndarray):
        valid = np.array([r.valid and r.descriptor is not None for r in results])
        desc = np.array([r.descriptor for r, ok in zip(results, valid, strict=True) if ok]).reshape(-1, len(DESCRIPTORS))
        # The first generation has no archive: its novelty is measured among itself.
        nov_valid = novelty(desc, self.archive if len(self.archive) else desc, self.config.k)
        nov = np.full(len(results), float(nov_valid.min()) if len(nov_valid) else 0.0)
        nov[valid] = nov_valid
        self.archive = np.concatenate([self.archive, desc])
        return zscore(nov), {"novelty/mean": float(nov.mean()), "novelty/archive": float(len(self.archive))}

    def _state(self) -> dict:
        return {"theta": self.theta, "archive": self.archive}

    def _load(self, state: dict) -> None:
        self.theta = np.asarray(state["theta"], dtype=np.float64)
        self.archive = np.asarray(state["archive"], dtype=np.float64).reshape(-1, len(DESCRIPTORS))
