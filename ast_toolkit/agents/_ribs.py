"""What MAP-Elites and CMA-ME share: a pyribs scheduler over the behaviour grid, checkpointed as data.

The archive is a :class:`ribs.archives.GridArchive` over the four behaviour descriptors of
:mod:`ast_toolkit.measures.behaviour`, ``COVERAGE_BINS`` cells each (the coverage grid of ``compare``),
and the objective is the campaign fitness. pyribs objects are not saved (that would need
pickling); the checkpoint is the seed and the history of (solutions, objectives, measures,
valid), which :meth:`RibsAgent._load` replays into a fresh scheduler, checking that it asks for the
same solutions again.

Invalid episodes (``Result.valid`` False) never enter the archive: the scheduler adds only the
valid candidates, and tells the emitters that each invalid one was not added (status 0) with the
lowest improvement value of the batch's valid candidates, so an ``EvolutionStrategyEmitter``'s
ranking puts it among the last; an emitter whose whole batch is invalid is told nothing.
"""

from __future__ import annotations

import numpy as np
from ribs.archives import GridArchive
from ribs.schedulers import Scheduler

from ast_toolkit.agents.base import Agent, Candidate, Result
from ast_toolkit.measures.behaviour import COVERAGE_BINS, DESCRIPTORS


class _ValidOnlyScheduler(Scheduler):
    """A pyribs scheduler that adds to its archive only the solutions marked valid in ``valid``, and
    tells an emitter nothing of a batch that is all invalid (pyribs 0.12's ``Scheduler.tell``, with
    that filter; an emitter told "nothing added" would restart from an elite of a maybe empty archive)."""

    valid: np.ndarray | None = None

    def tell(self, objective, measures, **fields) -> None:
        valid = self.valid
        if valid is None or valid.all():
            return super().tell(objective, measures, **fields)
        if self._last_called != "ask":
            raise RuntimeError("tell() was called without calling ask().")
        self._last_called = "tell"
        data = self._validate_tell_data({"objective": objective, "measures": measures, **fields})
        add_info = self._add_to_archives(data)
        pos = 0
        for emitter, n in zip(self._emitters, self._num_emitted, strict=True):
            end = pos + n
            if valid[pos:end].any():
                emitter.tell(**{name: None if arr is None else arr[pos:end] for name, arr in data.items()},
                             add_info={name: arr[pos:end] for name, arr in add_info.items()})
            pos = end
        return None

    def _add_to_archives(self, data):
        valid = self.valid
        if valid is None or valid.all():
            return super()._add_to_archives(data)
        n = len(valid)
        status, value = np.zeros(n, dtype=np.int32), np.zeros(n, dtype=np.float64)
        if valid.any():
            info = super()._add_to_archives({k: None if v is None else v[valid] for k, v in data.items()})
            status[valid] = info["status"]
            value[valid] = info["value"]
            value[~valid] = float(np.min(info["value"]))
        return {"status": status, "value": value}


class RibsAgent(Agent):
    """Base of the pyribs attackers: subclasses build the emitters in :meth:`emitters`."""

    append_only = ("history",)

    def __init__(self, params, space, rng):
        super().__init__(params, space, rng)
        self.seed = int(self.rng.integers(1, 2**31 - 1))
        self.history: list[tuple[list, list, list]] = []
        self._build()

    def emitters(self, archive: GridArchive, seed: int) -> list:
        raise NotImplementedError

    def _build(self) -> None:
        self.archive = GridArchive(
            solution_dim=self.space.dim, dims=[COVERAGE_BINS] * len(DESCRIPTORS),
            ranges=[(0.0, 1.0)] * len(DESCRIPTORS), seed=self.seed,
        )
        self.scheduler = _ValidOnlyScheduler(self.archive, self.emitters(self.archive, self.seed))
        self._solutions: np.ndarray | None = None

    def center(self) -> np.ndarray:
        return np.zeros(self.space.dim)

    def _ask(self) -> list[Candidate]:
        self._solutions = np.asarray(self.scheduler.ask(), dtype=np.float64)
        return [Candidate(x.copy()) for x in self._solutions]

    def _tell(self, asked: list[Candidate], results: list[Result], fitness: np.ndarray) -> dict[str, float]:
        valid = np.array([r.valid and r.descriptor is not None for r in results])
        measures = np.stack([r.descriptor if ok else np.zeros(len(DESCRIPTORS)) for r, ok in zip(results, valid, strict=True)])
        self._tell_scheduler(fitness, measures, valid)
        entry = (self._solutions.tolist(), fitness.tolist(), measures.tolist())
        self.history.append(entry if valid.all() else (*entry, valid.tolist()))
        stats = self.archive.stats
        return {"archive/cells": float(stats.num_elites), "archive/coverage": float(stats.coverage),
                "archive/qd_score": float(stats.qd_score)}

    def _tell_scheduler(self, fitness: np.ndarray, measures: np.ndarray, valid: np.ndarray) -> None:
        self.scheduler.valid = valid
        try:
            self.scheduler.tell(fitness, measures)
        finally:
            self.scheduler.valid = None

    def _state(self) -> dict:
        return {"seed": self.seed, "history": self.history}

    def _load(self, state: dict) -> None:
        self.seed = int(state["seed"])
        self._build()
        self.history = []
        for entry in state["history"]:
            sols, fit, meas = entry[:3]
            valid = np.asarray(entry[3], dtype=bool) if len(entry) > 3 else np.ones(len(fit), dtype=bool)
            again = np.asarray(self.scheduler.ask(), dtype=np.float64)
            if not np.array_equal(again, np.asarray(sols)):
                raise ValueError("replaying the pyribs history asked for other solutions (version change?)")
            self._tell_scheduler(np.asarray(fit), np.asarray(meas), valid)
            self.history.append(tuple(entry))
