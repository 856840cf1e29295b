"""Input families engineers test first: square waves and bang-bang, steps, pulses and doublets, the
3-2-1-1, and sticky piecewise-constant signals, each started by an event or a height.

A climb on the lanes' discrepancy d sees nothing of a defect that gives no signal until it fails (a
limiter only one lane reaches, a debounce a few frames off): d is exactly 0 until the input crosses
the line. These families put the flight-test manoeuvres and the lane-rate signals in the search space
on purpose, so grid, CMA-ES, MAP-Elites and random (or low-discrepancy) search all draw them.

Every family is one :class:`WaveformPolicy`: it waits for its trigger, ``offset_s`` later plays a
*pattern* of (u, frames) segments, cycling it for ``play_frames`` frames (0: to the end of the
episode), then holds u = 0; the MON delay is held at ``delay`` the whole episode. Triggers
(:data:`TRIGGERS`) fire once, at the first frame whose observation shows them (as in
:mod:`ast_toolkit.policies.event`): ``start`` (the first frame), ``height`` (the height of the centre
of gravity above the runway below ``height_ft``), ``flare`` (COM in FLARE), ``contact`` (the first
main-gear contact), ``com_mode`` / ``mon_mode`` (that lane's mode changes, on or after the first
frame below ``height_ft``). Time counts in frames of the scenario's ``fcc.frame_s``.

Each family is a parameterisation of theta in [-1, 1]^n (:data:`FAMILY_DIMS`); x is a coordinate.
The first three coordinates of the event-started families are the timing:

=========  ========================================================================================
trigger    6 equal bins of [-1, 1]: start, height, flare, contact, com_mode, mon_mode
height_ft  100 (x + 1): 0 to 200 ft
offset_s   1.5 (x + 1): 0 to 3 s after the trigger
=========  ========================================================================================

and the last is the delay (-1 no MON delay, +1 ``fcc.max_delay_s``). Between them:

* ``square`` (9 numbers; square wave and bang-bang): ``amplitude`` a = x; ``low`` l = x, the
  second level being a l: -1 a bang-bang between +a and -a, 0 a pulse train between a and 0, +1 a
  constant a; ``half_period`` h = round(256^((x + 1) / 2))
  frames, 1 (the lane rate) to 256; ``duty`` D = 0.5 + 0.45 x, the high level for
  round(2 h D) frames of each 2 h (at least 1, at most 2 h - 1); ``duration`` the wave plays
  for 0.05 (1600^((x + 1) / 2)) s, 0.05 to 80 s (a whole approach).
* ``pulse`` (7 numbers; steps, pulses and doublets): ``amplitude`` a = x; ``shape`` 3 equal bins,
  a step (a held to the end), a pulse (a for w), a doublet (a for w, then -a for w); ``width`` w =
  frame (T / frame)^((x + 1) / 2), one frame to T = 4 s.
* ``m3211`` (6 numbers; the 3-2-1-1 of flight test): ``amplitude`` a = x; ``unit`` w, one frame to
  2 s on the same log scale; the pattern a for 3 w, -a for 2 w, a for w, -a for w, once.
* ``piecewise`` (17 numbers; sticky piecewise-constant, Go-Explore's segments as a vector): no
  trigger (it starts at the first frame and plays the whole episode); 8 segments of (u = x,
  frames = round(1000^((x + 1) / 2)), 1 to 1000 frames), cycled, then the delay.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ast_toolkit.contract import OBSERVATION, Mode
from ast_toolkit.policies.base import DEFAULT_FRAME_S, Policy
from ast_toolkit.policies.event import number_in_range as _number

#: The trigger kinds, in the order of the bins of a family's trigger coordinate.
TRIGGERS = ("start", "height", "flare", "contact", "com_mode", "mon_mode")
HEIGHT_MAX_FT = 200.0
OFFSET_MAX_S = 3.0
#: Square wave: the longest half-period, frames; the shortest and longest duration, s.
HALF_PERIOD_MAX_FRAMES = 256
DURATION_MIN_S, DURATION_MAX_S = 0.05, 80.0
#: Pulse and doublet: the widest width, s; the 3-2-1-1's widest unit, s.
WIDTH_MAX_S = 4.0
UNIT_MAX_S = 2.0
#: Piecewise-constant: segments, and the longest segment, frames.
PIECES = 8
PIECE_MAX_FRAMES = 1000
#: Segments a pattern may hold, and the frames of its longest cycle (a spec beyond is refused).
MAX_PATTERN = 64
MAX_CYCLE_FRAMES = 200_000
#: theta's length of each family.
FAMILY_DIMS = {"square": 9, "pulse": 7, "m3211": 6, "piecewise": 2 * PIECES + 1}
PULSE_SHAPES = ("step", "pulse", "doublet")

_NAMES = [n for n, _ in OBSERVATION]
_SCALE = dict(OBSERVATION)
_H, _WOW, _COM, _MON = (_NAMES.index(n) for n in ("h_agl_ft", "main_wow", "com_mode", "mon_mode"))


def _count(where: str, value: Any, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise ValueError(f"{where}={value!r}: must be a whole number from {lo} to {hi}")
    return value


class WaveformPolicy(Policy):
    """A pattern of (u, frames) segments played from a trigger (see the module docstring).

    Args:
        pattern: ``[[u, frames], ...]``, u in [-1, 1], frames >= 1; at most 64 segments.
        trigger: one of :data:`TRIGGERS`.
        height_ft: the trigger height, 0-200 ft (``height``, ``com_mode``, ``mon_mode``).
        offset_s: from the trigger to the pattern's first frame, 0-3 s.
        play_frames: frames the pattern plays, cycling (0: to the end of the episode).
        delay: the action's MON delay, held the whole episode, in [-1, 1].
        frame_s: the scenario's frame period, s.

    Raises:
        ValueError: a value out of its range.
    """

    kind = "waveform"

    def __init__(self, pattern: list[list[float]], trigger: str = "start", height_ft: float = 100.0,
                 offset_s: float = 0.0, play_frames: int = 0, delay: float = 1.0,
                 frame_s: float = DEFAULT_FRAME_S):
        if not isinstance(pattern, list) or not 1 <= len(pattern) <= MAX_PATTERN:
            raise ValueError(f"pattern must be a list of 1 to {MAX_PATTERN} [u, frames] pairs")
        levels, lengths = [], []
        for i, seg in enumerate(pattern):
            if not isinstance(seg, list | tuple) or len(seg) != 2:
                raise ValueError(f"pattern[{i}] must be a pair [u, frames]")
            levels.append(_number(f"pattern[{i}].u", seg[0], -1.0, 1.0))
            lengths.append(_count(f"pattern[{i}].frames", seg[1], 1, MAX_CYCLE_FRAMES))
        if sum(lengths) > MAX_CYCLE_FRAMES:
            raise ValueError(f"pattern: {sum(lengths)} frames a cycle; at most {MAX_CYCLE_FRAMES}")
        if trigger not in TRIGGERS:
            raise ValueError(f"trigger={trigger!r}: must be one of {', '.join(TRIGGERS)}")
        self.trigger = TRIGGERS.index(trigger)
        self.height_ft = _number("height_ft", height_ft, 0.0, HEIGHT_MAX_FT)
        self.offset = int(round(_number("offset_s", offset_s, 0.0, OFFSET_MAX_S) / frame_s))
        self.play_frames = _count("play_frames", play_frames, 0, 10**9)
        self.delay = _number("delay", delay, -1.0, 1.0)
        _number("frame_s", frame_s, 1e-6, 1.0)
        self.cycle = np.repeat(np.asarray(levels), lengths)  # one cycle, frame by frame
        self.reset(np.random.default_rng(0))

    def reset(self, rng: np.random.Generator) -> None:
        self.k = 0
        self.start = -1  # the pattern's first frame, -1 before the trigger fired
        self._armed = False
        self._modes: tuple[int, int] | None = None

    def _fired(self, h_ft: float, wow: bool, modes: tuple[int, int]) -> bool:
        kind = self.trigger
        if kind == 0:
            return True
        if kind == 2:
            return modes[0] == Mode.FLARE
        if kind == 3:
            return wow
        if h_ft < self.height_ft:
            self._armed = True
        if kind == 1:
            return self._armed
        lane = kind - 4  # 0 COM, 1 MON
        return self._armed and self._modes is not None and modes[lane] != self._modes[lane]

    def act(self, obs: np.ndarray) -> np.ndarray:
        k = self.k
        self.k += 1
        if self.start < 0:
            h_ft = float(obs[_H]) * _SCALE["h_agl_ft"]
            wow = float(obs[_WOW]) > 0.5
            modes = (int(round(float(obs[_COM]) * _SCALE["com_mode"])),
                     int(round(float(obs[_MON]) * _SCALE["mon_mode"])))
            if self._fired(h_ft, wow, modes):
                self.start = k + self.offset
            self._modes = modes
        u = 0.0
        j = k - self.start
        if self.start >= 0 and j >= 0 and (self.play_frames == 0 or j < self.play_frames):
            u = float(self.cycle[j % self.cycle.size])
        return np.array([u, self.delay])


def _log_scale(x: float, lo: float, hi: float) -> float:
    """lo (hi / lo)^((x + 1) / 2): x = -1 gives lo, x = +1 gives hi."""
    return lo * (hi / lo) ** (0.5 * (x + 1.0))


def _timing(x: np.ndarray) -> dict[str, Any]:
    trig, h, off = (float(v) for v in x[:3])
    return {"trigger": TRIGGERS[min(len(TRIGGERS) - 1, int(0.5 * (trig + 1.0) * len(TRIGGERS)))],
            "height_ft": 0.5 * HEIGHT_MAX_FT * (h + 1.0), "offset_s": 0.5 * OFFSET_MAX_S * (off + 1.0)}


def _frames(seconds: float, frame_s: float) -> int:
    return max(1, int(round(seconds / frame_s)))


def decode(family: str, theta: np.ndarray | list[float], frame_s: float = DEFAULT_FRAME_S) -> dict[str, Any]:
    """The :class:`WaveformPolicy` arguments of a family's theta (values beyond [-1, 1] are clipped).

    Raises:
        ValueError: an unknown family, or theta of the wrong length.
    """
    if family not in FAMILY_DIMS:
        raise ValueError(f"unknown input family {family!r}; allowed: {', '.join(FAMILY_DIMS)}")
    x = np.clip(np.asarray(theta, dtype=np.float64), -1.0, 1.0)
    if x.shape != (FAMILY_DIMS[family],):
        raise ValueError(f"a {family} vector has {FAMILY_DIMS[family]} entries, got shape {x.shape}")
    delay = float(x[-1])
    if family == "piecewise":
        pattern = [[float(x[2 * i]), int(round(_log_scale(float(x[2 * i + 1]), 1.0, PIECE_MAX_FRAMES)))]
                   for i in range(PIECES)]
        return {"pattern": pattern, "trigger": "start", "play_frames": 0, "delay": delay, "frame_s": frame_s}
    spec = _timing(x) | {"delay": delay, "frame_s": frame_s}
    a = float(x[3])
    if family == "square":
        low, hp_x, duty_x, dur_x = (float(v) for v in x[4:8])
        half = int(round(_log_scale(hp_x, 1.0, HALF_PERIOD_MAX_FRAMES)))
        high = min(2 * half - 1, max(1, int(round(2 * half * (0.5 + 0.45 * duty_x))))) if half > 1 else 1
        pattern = [[a, high], [a * low, 2 * half - high]]
        play = _frames(_log_scale(dur_x, DURATION_MIN_S, DURATION_MAX_S), frame_s)
        return spec | {"pattern": pattern, "play_frames": play}
    if family == "pulse":
        shape = PULSE_SHAPES[min(len(PULSE_SHAPES) - 1, int(0.5 * (float(x[4]) + 1.0) * len(PULSE_SHAPES)))]
        w = _frames(_log_scale(float(x[5]), frame_s, WIDTH_MAX_S), frame_s)
        if shape == "step":
            return spec | {"pattern": [[a, 1]], "play_frames": 0}
        pattern = [[a, w]] if shape == "pulse" else [[a, w], [-a, w]]
        return spec | {"pattern": pattern, "play_frames": sum(f for _, f in pattern)}
    w = _frames(_log_scale(float(x[4]), frame_s, UNIT_MAX_S), frame_s)  # m3211
    pattern = [[a, 3 * w], [-a, 2 * w], [a, w], [-a, w]]
    return spec | {"pattern": pattern, "play_frames": 7 * w}


def family_policy(family: str, theta: np.ndarray | list[float], frame_s: float = DEFAULT_FRAME_S) -> WaveformPolicy:
    """The :class:`WaveformPolicy` of a family's vector theta (see :func:`decode`)."""
    return WaveformPolicy(**decode(family, theta, frame_s))
