"""Go-Explore: a branching search over the flight, first return to a cell, then explore from it.

Sources: Ecoffet et al., *First return, then explore* (Nature 590, 2021) and its preprint
*Go-Explore* (2019); the SISL AST Toolbox's Go-Explore solver (Koren and Kochenderfer 2020,
*Adaptive Stress Testing without Domain Heuristics using Go-Explore*), which keeps each cell's best
trajectory and weights cells by how often they were chosen and seen.

* **Cells.** Every frame an episode flies falls in a cell of the observations the policy saw
  (:data:`~ast_toolkit.contract.OBSERVATION`): the band of the height above ground, the band of the
  vertical speed, weight on wheels, COM's and MON's modes, the band of the sustained d (the smallest d of the last ``d_window_frames`` frames, in units of
  the monitor threshold), the band of the integrator gap |I_COM - I_MON| and the band of the monitor's count
  (in units of ``confirm_frames``). The bands' edges are hyper-parameters.
* **Archive.** For each cell, the flight that first reached it and the frame where it did (the
  cut), with the flight's episode seed; a later flight replaces it when it reaches the cell with a
  higher score (the sum of d/threshold over the frames up to the cut, the AST reward), or the same
  score sooner (the paper's rule). Each cell counts the episodes that visited it (seen) and the
  candidates that started from it (chosen). A cell reached on an episode's last frame is terminal
  and never chosen (nothing follows it).
* **Selection.** A cell is chosen with probability proportional to
  ``(1/sqrt(1 + chosen) + 1/sqrt(1 + seen)) * (1 + trip_preference) ** level``, the count-based
  weights of the papers times a preference for cells closer to a trip: ``level`` is the cell's d
  band plus its count band. A share ``root_fraction`` of each generation (all of it while no cell
  can be chosen) starts from the beginning instead, with a fresh episode seed drawn from the
  attacker's generator (so with ``[dispersion]`` on, other starts are explored).
* **Return, then explore.** A candidate is a :mod:`~ast_toolkit.policies.branch` chain: the chosen
  cell's flight up to its cut (its segments that start before it, replayed exactly: the simulator
  is deterministic, the chain open loop, and the candidate carries the cell's episode seed in
  ``Candidate.seed``), then a new sticky-random segment from the cut for ``explore_frames`` frames
  (then nominal), of shape theta drawn uniformly in [-1, 1]^5 and a seed of its own.

**Budget.** Every candidate is one whole episode from the start of the approach: the replayed
prefix is flown again and counts in the campaign's simulated seconds like the rest; each flight
counts one episode. **Size.** The archive stores flights as rows ``[parent, start, segment seed,
frames, episode seed, 5 shape numbers]`` (``flights``, append-only: the campaign keeps them in
``history.jsonl``) and each cell as a few numbers; a candidate's policy spec holds its chain, at most
``max_depth`` segments of about 60 bytes each (a cell whose chain is that deep is not chosen), so
``best.json``, the traces and ``candidates.jsonl`` stay small.

Invalid episodes (``Result.valid`` False) enter no cell and count no visit; a result without
observations (an attacker test's stand-in) adds nothing either.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np
from pydantic import Field, field_validator

from ast_toolkit.agents.base import Agent, AgentConfig, AgentError, Candidate, Result, register
from ast_toolkit.contract import OBSERVATION
from ast_toolkit.policies.branch import extend

_OBS = {name: i for i, (name, _) in enumerate(OBSERVATION)}
_SCALE = dict(OBSERVATION)


class GoExploreConfig(AgentConfig):
    population: int = Field(8, ge=1, le=10_000)
    """candidates per generation"""
    root_fraction: float = Field(0.25, ge=0.0, le=1.0)
    """share of each generation that starts from frame 0 with a fresh episode seed"""
    explore_frames: int = Field(300, ge=0, le=1_000_000)
    """frames of a new exploration segment, then the nominal action; 0 = to the end of the episode"""
    max_depth: int = Field(24, ge=1, le=1000)
    """segments a chain may hold: a cell whose return would need more is not chosen"""
    trip_preference: float = Field(0.5, ge=0.0, le=100.0)
    """selection weight factor (1 + this) per level (d band + monitor-count band) of a cell"""
    mutation_fraction: float = Field(0.5, ge=0.0, le=1.0)
    """share of the returns whose new segment is a perturbation of the segment that was flying at the
    cell (theta + mutation_sigma N(0, I), clipped); the others, and every root, draw theta uniformly"""
    mutation_sigma: float = Field(0.2, ge=0.0, le=2.0)
    """standard deviation of that perturbation, in units of theta"""
    d_window_frames: int = Field(5, ge=1, le=1000)
    """d of a frame's cell is the smallest d of the last this many frames (the sustained d the monitor
    confirms; 5 = the default monitor.confirm_frames), so a one-frame spike does not raise its band"""
    height_edges_ft: tuple[float, ...] = (9.0, 10.0, 12.0, 15.0, 20.0, 30.0, 50.0, 100.0, 200.0, 400.0, 700.0)
    """edges of the height bands (above ground), ft"""
    hdot_edges_fps: tuple[float, ...] = (-10.0, -6.0, -3.0, 0.0)
    """edges of the vertical-speed bands, ft/s"""
    d_edges: tuple[float, ...] = (0.25, 0.5, 0.75, 1.0)
    """edges of the d bands, in units of monitor.threshold_deg"""
    gap_edges_deg: tuple[float, ...] = (0.5, 1.0, 2.0, 3.0)
    """edges of the integrator-gap bands, deg"""
    count_edges: tuple[float, ...] = (0.1, 0.3, 0.5, 0.7)
    """edges of the monitor-count bands, in units of monitor.confirm_frames"""

    @field_validator("height_edges_ft", "hdot_edges_fps", "d_edges", "gap_edges_deg", "count_edges")
    @classmethod
    def _increasing(cls, edges: tuple[float, ...]) -> tuple[float, ...]:
        if not all(math.isfinite(e) for e in edges) or any(b <= a for a, b in zip(edges, edges[1:], strict=False)):
            raise ValueError("must be finite numbers in increasing order")
        return edges


# A cell's record in the archive: these fields, in this order (a JSON list per cell).
FLIGHT, CUT, SCORE, SEEN, CHOSEN, LEVEL, DEPTH, TERMINAL = range(8)
# A flight's row: the parent flight (-1: from the start), the new segment's start, seed and frames,
# the episode seed, then the new segment's shape (theta).
PARENT, START, SEG_SEED, FRAMES, EPISODE_SEED, SHAPE = range(6)


@register
class GoExplore(Agent):
    name = "go_explore"
    Config = GoExploreConfig
    default_policy = "branch"
    append_only = ("flights",)
    DEGENERATE: ClassVar[dict | None] = None

    def __init__(self, params, space, rng):
        super().__init__(params, space, rng)
        if space.name != "branch":  # a return is a chain of segments: no other policy can replay one
            raise AgentError(f"attacker {self.name!r} flies the branch parameterisation (leave campaign.policy out), "
                             f"not {space.name!r}")
        c = self.config
        self._edges = (c.height_edges_ft, c.hdot_edges_fps, (0.5,), (0.5, 1.5), (0.5, 1.5), c.d_edges,
                       c.gap_edges_deg, c.count_edges)
        self._radix = [len(e) + 1 for e in self._edges]
        self.cells: dict[str, list] = {}
        self.flights: list[list] = []
        self._chains: dict[int, list[list[float]]] = {}
        self._asked_flights: list[int] = []

    @property
    def wants_transitions(self) -> bool:
        return True

    # -- cells ----------------------------------------------------------------------------------

    def cell_parts(self, observations: np.ndarray) -> np.ndarray:
        """(T, 8) band indices of each frame's cell: height, vertical speed, weight on wheels, COM's
        mode, MON's mode, sustained d (the smallest d of the last ``d_window_frames`` frames),
        integrator gap, monitor count."""
        o = np.asarray(observations, dtype=np.float64)
        d = o[:, _OBS["d_deg"]]  # d / threshold
        w = self.config.d_window_frames
        if w > 1 and len(d):
            padded = np.concatenate([np.zeros(w - 1), d])  # before the first frame: no d
            d = np.lib.stride_tricks.sliding_window_view(padded, w).min(axis=1)
        values = (
            o[:, _OBS["h_agl_ft"]] * _SCALE["h_agl_ft"],
            o[:, _OBS["hdot_fps"]] * _SCALE["hdot_fps"],
            o[:, _OBS["main_wow"]],
            o[:, _OBS["com_mode"]] * _SCALE["com_mode"],
            o[:, _OBS["mon_mode"]] * _SCALE["mon_mode"],
            d,
            np.abs(o[:, _OBS["com_integrator_deg"]] - o[:, _OBS["mon_integrator_deg"]]) * _SCALE["com_integrator_deg"],
            o[:, _OBS["monitor_count"]],  # count / confirm_frames
        )
        return np.stack([np.searchsorted(e, v, side="right") for e, v in zip(self._edges, values, strict=True)], axis=1)

    def _level(self, parts: np.ndarray) -> int:
        return int(parts[5] + parts[7])

    def chain(self, flight: int) -> list[list[float]]:
        """The branch rows flight ``flight`` flew (its parent's rows before its start, then its own)."""
        if flight not in self._chains:
            row = self.flights[flight]
            prefix = self.chain(int(row[PARENT])) if row[PARENT] >= 0 else []
            self._chains[flight] = extend(prefix, int(row[START]), int(row[SEG_SEED]), int(row[FRAMES]),
                                          row[SHAPE:])
        return self._chains[flight]

    def _prefix(self, flight: int, cut: int) -> list[list[float]]:
        """The rows of flight ``flight``'s chain that start before frame ``cut`` (copies)."""
        return [list(r) for r in self.chain(flight) if r[0] < cut]

    def selectable(self) -> list[str]:
        """Keys of the cells that can be chosen (not terminal, chain not at ``max_depth``)."""
        return [k for k, cell in self.cells.items() if not cell[TERMINAL] and cell[DEPTH] <= self.config.max_depth]

    def weights(self, keys: list[str]) -> np.ndarray:
        """The selection weights of the cells ``keys`` (see the module docstring), not normalised."""
        c = self.config
        cells = [self.cells[k] for k in keys]
        chosen = np.array([x[CHOSEN] for x in cells], dtype=np.float64)
        seen = np.array([x[SEEN] for x in cells], dtype=np.float64)
        level = np.array([x[LEVEL] for x in cells], dtype=np.float64)
        return (1.0 / np.sqrt(1.0 + chosen) + 1.0 / np.sqrt(1.0 + seen)) * (1.0 + c.trip_preference) ** level

    # -- ask / tell -----------------------------------------------------------------------------

    def _ask(self) -> list[Candidate]:
        c = self.config
        keys = self.selectable()
        n_root = c.population if not keys else int(round(c.root_fraction * c.population))  # half to even
        picks: list[str | None] = [None] * n_root
        if c.population > n_root:
            w = self.weights(keys)
            picks += [keys[i] for i in self.rng.choice(len(keys), size=c.population - n_root, p=w / w.sum())]
        out = []
        for key in picks:
            theta = self.rng.uniform(-1.0, 1.0, self.space.dim)
            seg_seed = int(self.rng.integers(0, 2**31))
            if key is None:
                parent, cut, episode_seed, prefix = -1, 0, int(self.rng.integers(0, 2**31)), []
            else:
                cell = self.cells[key]
                cell[CHOSEN] += 1
                parent, cut = int(cell[FLIGHT]), int(cell[CUT])
                episode_seed = int(self.flights[parent][EPISODE_SEED])
                prefix = self._prefix(parent, cut)
                # The segment flying at the cut (the last one of the prefix, while it still acts).
                flying = prefix[-1] if prefix and (not prefix[-1][2] or cut < prefix[-1][0] + prefix[-1][2]) else None
                if flying is not None and len(flying) == 3 + self.space.dim and self.rng.random() < c.mutation_fraction:
                    theta = np.clip(np.asarray(flying[3:]) + c.mutation_sigma * self.rng.standard_normal(self.space.dim),
                                    -1.0, 1.0)
            theta = np.round(theta, 3)  # 3 decimals: short specs
            self.flights.append([parent, cut, seg_seed, c.explore_frames, episode_seed, *theta.tolist()])
            out.append(Candidate(theta, extra={"prefix": prefix, "start": cut, "seed": seg_seed,
                                               "frames": c.explore_frames}, seed=episode_seed))
        self._asked_flights = list(range(len(self.flights) - len(out), len(self.flights)))
        return out

    def _tell(self, asked: list[Candidate], results: list[Result], fitness: np.ndarray) -> dict[str, float]:
        new = 0
        for flight, result in zip(self._asked_flights, results, strict=True):
            if not result.valid or result.observations is None or len(result.observations) == 0:
                continue  # evidence of nothing: no cell, no visit
            new += self._add(flight, np.asarray(result.observations))
        keys = self.selectable()
        levels = [cell[LEVEL] for cell in self.cells.values()]
        return {"go_explore/cells": float(len(self.cells)), "go_explore/new_cells": float(new),
                "go_explore/selectable": float(len(keys)), "go_explore/max_level": float(max(levels, default=0)),
                "go_explore/max_depth": float(max((cell[DEPTH] for cell in self.cells.values()), default=0))}

    def _add(self, flight: int, observations: np.ndarray) -> int:
        """Enter the cells flight ``flight`` visited (observations (T, 17)); return how many are new."""
        parts = self.cell_parts(observations)
        codes = np.ravel_multi_index(tuple(np.minimum(parts, np.array(self._radix) - 1).T), self._radix)
        _, first = np.unique(codes, return_index=True)
        score = np.cumsum(observations[:, _OBS["d_deg"]])
        last = len(observations) - 1
        new = 0
        for k in sorted(int(i) for i in first):
            key = ".".join(str(int(x)) for x in parts[k])
            depth = len(self._prefix(flight, k)) + 1  # segments of a chain that returns here
            cand = [flight, k, float(score[k]), 1, 0, self._level(parts[k]), depth, k == last]
            cell = self.cells.get(key)
            if cell is None:
                self.cells[key] = cand
                new += 1
                continue
            cell[SEEN] += 1
            if cand[SCORE] > cell[SCORE] or (cand[SCORE] == cell[SCORE] and k < cell[CUT]):
                cell[FLIGHT], cell[CUT], cell[SCORE], cell[DEPTH], cell[TERMINAL] = flight, k, cand[SCORE], depth, k == last
        return new

    # -- state ----------------------------------------------------------------------------------

    def _state(self) -> dict[str, Any]:
        return {"cells": {k: list(v) for k, v in self.cells.items()}, "flights": [list(f) for f in self.flights]}

    def _load(self, state: dict[str, Any]) -> None:
        self.cells = {str(k): [int(v[0]), int(v[1]), float(v[2]), int(v[3]), int(v[4]), int(v[5]), int(v[6]),
                               bool(v[7])] for k, v in state["cells"].items()}
        self.flights = [[*(int(x) for x in f[:SHAPE]), *(float(x) for x in f[SHAPE:])] for f in state["flights"]]
        self._chains = {}
