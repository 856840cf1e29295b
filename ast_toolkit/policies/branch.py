"""Open-loop branch policies: what the branching search (Go-Explore) flies and replays.

Two kinds, both plain data:

* ``sticky``: an exploration segment, sticky random actions (the exploration of Ecoffet et al.,
  *First return, then explore*, Nature 2021). On its first frame it draws an action; on each later
  frame it keeps the previous (u, delay) with probability ``p_keep`` and otherwise draws a new one,
  ``u = clip(u_mean + u_spread z1)``, ``delay = clip(delay_mean + delay_spread z2)``, z ~ N(0, 1),
  clipped to [-1, 1]. The draws come from a generator seeded by the segment's own ``seed`` and are
  made in frame order, so the segment's actions are a function of its seed and its local frame
  counter alone (not of the observations, not of the episode). After ``frames`` frames (0: never)
  it flies the nominal action (0, -1): no input, no MON delay. Its five shape numbers, each in
  [-1, 1] (:data:`SEGMENT_SHAPE`), span the three mechanisms: a mean hold of one frame (``hold``
  -1) with a wide u spread and the delay held at +1 toggles u near the frame rate with the largest
  MON delay; a long hold (3 s at ``hold`` +1) with a small spread around a bias is a slow drift; a
  long hold with ``u_mean`` near +-1 is a held pull or push.
* ``branch``: a chain of segments. Segment i starts at frame ``start_i`` (strictly increasing, the
  first at 0 or later; before it the action is nominal); at frame k the policy acts with the last
  segment whose start is <= k, that segment's clock counted from its start. The chain is stored as
  rows of 8 numbers ``[start_frame, seed, frames, hold, u_mean, u_spread, delay_mean,
  delay_spread]`` (:data:`ROW`), about 60 bytes each in JSON.

Because the simulator is deterministic and a chain is open loop, flying a chain's first segments
with the same episode seed returns exactly to the state at any frame before the next segment's
start: the branching search returns to a cell by keeping the segments that start before the cell's
frame and appending a new one there (:func:`extend`).

The ``branch`` parameterisation (:func:`branch_policy`, named in
:func:`ast_toolkit.policies.params.parameterisation`): theta is the new segment's five
shape numbers in [-1, 1]; a candidate's ``extra`` carries the rest, ``prefix`` (the rows kept),
``start``, ``seed`` and ``frames`` of the new segment. Without them theta is one segment from frame
0 to the end, seed 0, so any attacker can search the segment shapes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

import ast_toolkit.seeds as seeds
from ast_toolkit.policies.base import DEFAULT_FRAME_S, Policy

#: The shape numbers of a segment, in the order of theta and of a chain row.
SEGMENT_SHAPE = ("hold", "u_mean", "u_spread", "delay_mean", "delay_spread")
#: A chain row: where the segment starts (frame), its generator seed, its length (frames, 0 = to the
#: end of the episode), then its shape.
ROW = ("start_frame", "seed", "frames") + SEGMENT_SHAPE
#: The longest mean hold of a segment (``hold`` = +1), s.
HOLD_MAX_S = 3.0
#: The widest spread of u and of the delay (``u_spread`` = +1), in action units of one standard
#: deviation: with u_mean 0, two draws in three are clipped to +-1.
SPREAD_MAX = 3.0
#: Segments a chain may hold (a spec with more is refused; the branching search keeps far fewer).
MAX_SEGMENTS = 1000
_NOMINAL = (0.0, -1.0)


def _unit(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or abs(value) > 1:
        raise ValueError(f"{name}={value!r}: must be a finite number in [-1, 1]")
    return float(value)


def _whole(name: str, value: Any, lo: int = 0) -> int:
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int) or value < lo:
        raise ValueError(f"{name}={value!r}: must be an integer >= {lo}")
    return value


def p_keep(hold: float, frame_s: float) -> float:
    """The probability of keeping the previous action at one frame, for the shape number ``hold``
    in [-1, 1]: the mean hold time runs log-uniformly from one frame (p 0) to ``HOLD_MAX_S``."""
    frames = max(1.0, HOLD_MAX_S / frame_s) ** (0.5 * (hold + 1.0))
    return 1.0 - 1.0 / frames


class StickyPolicy(Policy):
    """One exploration segment: sticky random actions from its own seed (see the module docstring).

    Args:
        seed: the segment's generator seed (an integer >= 0).
        frames: frames it acts, then nominal; 0 = to the end of the episode.
        hold, u_mean, u_spread, delay_mean, delay_spread: the shape, each in [-1, 1]; the spreads
            map to 0 .. ``SPREAD_MAX`` standard deviations.
        frame_s: the frame period, s (the hold time is in seconds).
    """

    kind = "sticky"

    def __init__(self, seed: int = 0, frames: int = 0, hold: float = 0.0, u_mean: float = 0.0, u_spread: float = 0.0,
                 delay_mean: float = 1.0, delay_spread: float = -1.0, frame_s: float = DEFAULT_FRAME_S):
        self.seed = _whole("seed", seed)
        self.frames = _whole("frames", frames)
        shape = [_unit(n, v) for n, v in zip(SEGMENT_SHAPE, (hold, u_mean, u_spread, delay_mean, delay_spread),
                                             strict=True)]
        if isinstance(frame_s, bool) or not isinstance(frame_s, int | float) or not 0 < frame_s < 1:
            raise ValueError(f"frame_s={frame_s!r}: must be a number of seconds in (0, 1)")
        self.p_keep = p_keep(shape[0], frame_s)
        self.u_mean, self.d_mean = shape[1], shape[3]
        self.u_sd = SPREAD_MAX * 0.5 * (shape[2] + 1.0)
        self.d_sd = SPREAD_MAX * 0.5 * (shape[4] + 1.0)
        self.restart()

    def restart(self) -> None:
        """Back to the segment's first frame (its clock and its generator)."""
        self.k = 0
        self.rng = np.random.default_rng([self.seed, seeds.SEGMENT])
        self.action = np.array(_NOMINAL)

    def reset(self, rng: np.random.Generator) -> None:
        self.restart()  # the episode's generator is not used: the segment's own seed decides

    def act(self, obs: np.ndarray) -> np.ndarray:
        k = self.k
        self.k += 1
        if self.frames and k >= self.frames:
            return np.array(_NOMINAL)
        if k == 0 or self.rng.random() >= self.p_keep:
            z = self.rng.standard_normal(2)
            self.action = np.clip([self.u_mean + self.u_sd * z[0], self.d_mean + self.d_sd * z[1]], -1.0, 1.0)
        return self.action.copy()


def _check_rows(segments: Any) -> list[list[float]]:
    if not isinstance(segments, list | tuple) or len(segments) > MAX_SEGMENTS:
        raise ValueError(f"segments: must be a list of at most {MAX_SEGMENTS} rows {list(ROW)}")
    rows, last = [], -1
    for i, row in enumerate(segments):
        if not isinstance(row, list | tuple) or len(row) != len(ROW):
            raise ValueError(f"segments[{i}]: must be a row of {len(ROW)} numbers {list(ROW)}")
        start = _whole(f"segments[{i}].start_frame", row[0])
        if start <= last:
            raise ValueError(f"segments[{i}].start_frame={start}: the starts must increase (previous {last})")
        last = start
        seed = _whole(f"segments[{i}].seed", row[1])
        frames = _whole(f"segments[{i}].frames", row[2])
        shape = [_unit(f"segments[{i}].{n}", v) for n, v in zip(SEGMENT_SHAPE, row[3:], strict=True)]
        rows.append([start, seed, frames, *shape])
    return rows


class BranchPolicy(Policy):
    """A chain of :class:`StickyPolicy` segments (see the module docstring).

    Args:
        segments: rows ``[start_frame, seed, frames, hold, u_mean, u_spread, delay_mean,
            delay_spread]``, starts strictly increasing.
        frame_s: the frame period, s.

    Raises:
        ValueError: a row that is not of that form, naming it.
    """

    kind = "branch"

    def __init__(self, segments: Sequence[Sequence[float]] = (), frame_s: float = DEFAULT_FRAME_S):
        rows = _check_rows(list(segments))
        self.starts = [int(r[0]) for r in rows]
        self.segments = [StickyPolicy(int(r[1]), int(r[2]), *r[3:], frame_s=frame_s) for r in rows]
        self.reset(np.random.default_rng(0))

    def reset(self, rng: np.random.Generator) -> None:
        self.k = 0
        self.active = -1

    def act(self, obs: np.ndarray) -> np.ndarray:
        k = self.k
        self.k += 1
        while self.active + 1 < len(self.starts) and self.starts[self.active + 1] <= k:
            self.active += 1
            self.segments[self.active].restart()
        if self.active < 0:
            return np.array(_NOMINAL)
        return self.segments[self.active].act(obs)


def extend(prefix: Sequence[Sequence[float]], start: int, seed: int, frames: int,
           shape: Sequence[float]) -> list[list[float]]:
    """The chain that flies ``prefix`` up to frame ``start`` and the new segment from there: the rows
    of ``prefix`` that start before ``start``, then ``[start, seed, frames, *shape]``."""
    kept = [list(r) for r in prefix if int(r[0]) < start]
    return [*kept, [int(start), int(seed), int(frames), *(float(x) for x in shape)]]


def branch_policy(theta: np.ndarray, frame_s: float = DEFAULT_FRAME_S, prefix: Sequence[Sequence[float]] = (),
                  start: int = 0, seed: int = 0, frames: int = 0) -> BranchPolicy:
    """The ``branch`` parameterisation's policy: ``prefix`` to frame ``start``, then the segment of shape
    ``theta`` (5,) (clipped to [-1, 1]), ``seed`` and ``frames``."""
    shape = np.clip(np.asarray(theta, dtype=np.float64), -1.0, 1.0)
    if shape.shape != (len(SEGMENT_SHAPE),):
        raise ValueError(f"a branch segment has {len(SEGMENT_SHAPE)} shape numbers, got shape {shape.shape}")
    return BranchPolicy(extend(prefix, start, seed, frames, shape.tolist()), frame_s=frame_s)

