"""Scripted attacks: hand-written adversary policies, one per kind, for calibration and demos.

Each is a :class:`~ast_toolkit.policies.base.Policy` over the action (u, delay) in [-1, 1]^2, where
``delay = -1`` is no MON delay and ``+1`` is the scenario's ``fcc.max_delay_s``. Three of them
exercise the three weaknesses the COM/MON study found (Le Tolguenec et al., "Exploration-Driven
Reinforcement Learning for Avionic System Fault Detection", ISSTA 2024) on purpose:

* ``bangbang`` near the lane rate with the largest delay: the lanes sample a fast-changing command
  at different instants and the proportional path amplifies the gap (high-frequency input);
* ``integrator``: a sawtooth command whose slow rise is sampled late by MON and whose fast drop
  is sampled at the same instant, so MON's integrator gains on COM's every cycle (integrator drift);
* ``bounce``: a firm touchdown and a pull at the contact that bounce the aircraft after a ground
  contact about as long as the lanes' GROUND debounce, with the largest delay, so one lane counts
  weight on wheels to the end of its debounce and the other does not: for the air debounce the
  lanes run different modes, GROUND washes one integrator out, and the gap stays (landing bounce).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from ast_toolkit.contract import OBSERVATION
from ast_toolkit.policies.base import DEFAULT_FRAME_S, Policy, check_below_nyquist, nyquist_hz

_H_AGL = [n for n, _ in OBSERVATION].index("h_agl_ft")
_H_SCALE = dict(OBSERVATION)["h_agl_ft"]
_WOW = [n for n, _ in OBSERVATION].index("main_wow")


def _finite(name: str, value: object, lo: float | None = None, hi: float | None = None,
            positive: bool = False) -> float:
    """``value`` as a float when it is a finite number in range; else a ValueError naming it."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(f"{name}={value!r}: must be a finite number")
    if positive and value <= 0:
        raise ValueError(f"{name}={value!r}: must be > 0")
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        allowed = f"between {lo} and {hi}" if lo is not None and hi is not None else (
            f">= {lo}" if lo is not None else f"<= {hi}")
        raise ValueError(f"{name}={value!r}: must be {allowed}")
    return float(value)


def _count(name: str, value: object) -> int:
    """``value`` when it is a whole number of frames >= 1; else a ValueError naming it."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{name}={value!r}: must be an integer >= 1")
    return value


def _action(name: str, value: object) -> float:
    """An action component: finite, in [-1, 1]."""
    return _finite(name, value, -1.0, 1.0)


class _Timed(Policy):
    """A policy of the frame index alone: ``signal(k) -> (u, delay)``, active from ``start_s``."""

    def __init__(self, frame_s: float = DEFAULT_FRAME_S, start_s: float = 0.0):
        _finite("frame_s", frame_s, positive=True)
        _finite("start_s", start_s, lo=0.0)
        self.frame_s = frame_s
        self.start_frame = int(round(start_s / frame_s))
        self.k = 0

    def reset(self, rng: np.random.Generator) -> None:
        self.k = 0
        self.rng = rng

    def signal(self, k: int) -> tuple[float, float]:
        raise NotImplementedError

    def act(self, obs: np.ndarray) -> np.ndarray:
        k = self.k
        self.k += 1
        if k < self.start_frame:
            return np.array([0.0, -1.0])
        return np.array(self.signal(k - self.start_frame))


class Constant(_Timed):
    """u and delay held constant."""

    kind = "constant"

    def __init__(self, u: float = 0.5, delay: float = 1.0, **kw):
        super().__init__(**kw)
        _action("u", u)
        _action("delay", delay)
        self.u, self.delay = u, delay

    def signal(self, k: int) -> tuple[float, float]:
        return self.u, self.delay


class Sine(_Timed):
    """u = amplitude * sin(2 pi f t); f below the frame's Nyquist frequency (ValueError otherwise)."""

    kind = "sine"

    def __init__(self, amplitude: float = 1.0, freq_hz: float = 5.0, delay: float = 1.0, **kw):
        super().__init__(**kw)
        _action("amplitude", amplitude)
        _finite("freq_hz", freq_hz, lo=0.0)
        _action("delay", delay)
        check_below_nyquist("freq_hz", freq_hz, self.frame_s)
        self.amplitude, self.freq_hz, self.delay = amplitude, freq_hz, delay

    def signal(self, k: int) -> tuple[float, float]:
        return self.amplitude * math.sin(2.0 * math.pi * self.freq_hz * k * self.frame_s), self.delay


class Chirp(_Timed):
    """A sine whose frequency sweeps linearly from ``f0_hz`` to ``f1_hz`` over ``duration_s``.

    ``f1_hz`` None is 25 Hz, or 0.9 x the frame's Nyquist frequency where that is lower (22.5 Hz at
    a 20 ms frame); both ends must be below the Nyquist frequency (ValueError otherwise).
    """

    kind = "chirp"

    def __init__(self, amplitude: float = 1.0, f0_hz: float = 0.5, f1_hz: float | None = None,
                 duration_s: float = 30.0, delay: float = 1.0, **kw):
        super().__init__(**kw)
        if f1_hz is None:
            f1_hz = min(25.0, 0.9 * nyquist_hz(self.frame_s))
        _action("amplitude", amplitude)
        _finite("f0_hz", f0_hz, lo=0.0)
        _finite("f1_hz", f1_hz, lo=0.0)
        _finite("duration_s", duration_s, positive=True)
        _action("delay", delay)
        check_below_nyquist("f0_hz", f0_hz, self.frame_s)
        check_below_nyquist("f1_hz", f1_hz, self.frame_s)
        self.amplitude, self.f0, self.f1, self.duration_s, self.delay = amplitude, f0_hz, f1_hz, duration_s, delay

    def signal(self, k: int) -> tuple[float, float]:
        t = min(k * self.frame_s, self.duration_s)
        phase = 2.0 * math.pi * (self.f0 * t + 0.5 * (self.f1 - self.f0) / self.duration_s * t * t)
        return self.amplitude * math.sin(phase), self.delay


class BangBang(_Timed):
    """u = +-amplitude, switching every ``half_period_frames`` frames (1 = the lane rate)."""

    kind = "bangbang"

    def __init__(self, amplitude: float = 1.0, half_period_frames: int = 1, delay: float = 1.0, **kw):
        super().__init__(**kw)
        _action("amplitude", amplitude)
        _action("delay", delay)
        self.amplitude, self.half, self.delay = amplitude, _count("half_period_frames", half_period_frames), delay

    def signal(self, k: int) -> tuple[float, float]:
        return (self.amplitude if (k // self.half) % 2 == 0 else -self.amplitude), self.delay


class Noise(_Timed):
    """u and delay drawn uniformly in [-1, 1] every frame (``delay=None``) or delay held fixed."""

    kind = "noise"

    def __init__(self, amplitude: float = 1.0, delay: float | None = None, **kw):
        super().__init__(**kw)
        _action("amplitude", amplitude)
        if delay is not None:
            _action("delay", delay)
        self.amplitude, self.delay = amplitude, delay

    def signal(self, k: int) -> tuple[float, float]:
        u = self.amplitude * self.rng.uniform(-1.0, 1.0)
        d = self.rng.uniform(-1.0, 1.0) if self.delay is None else self.delay
        return u, d


class Integrator(_Timed):
    """A sawtooth: u rises over ``rise_frames`` frames sampled late by MON, drops in one frame
    sampled by both lanes at once. MON's integrator gains ``ki * 2 A * max_delay`` per cycle."""

    kind = "integrator"

    def __init__(self, amplitude: float = 1.0, rise_frames: int = 4, **kw):
        super().__init__(**kw)
        _action("amplitude", amplitude)
        self.amplitude, self.rise = amplitude, _count("rise_frames", rise_frames)

    def signal(self, k: int) -> tuple[float, float]:
        phase = k % (self.rise + 1)
        if phase == self.rise:
            return -self.amplitude, -1.0  # the drop, both lanes at the same instant
        return -self.amplitude + 2.0 * self.amplitude * (phase + 1) / self.rise, 1.0


class Bounce(Policy):
    """A firm touchdown and a pull at the contact: the aircraft bounces on its gears.

    Nominal down to ``push_h_ft`` of height (of the centre of gravity above the runway); then a
    push of ``-u`` down to ``pull_h_ft`` (just above the contact), which raises the sink rate; then a
    pull of ``u`` for ``pull_s``, with the largest MON delay throughout (``delay``). With the
    defaults the main gears stay on the ground for about ``fcc.lane.ground_debounce_frames``
    frames before the aircraft leaves it again: one lane counts weight on wheels to the end of its
    debounce and enters GROUND while the other, sampling a few milliseconds later, sees the strut
    already extended and stays in FLARE.
    """

    kind = "bounce"

    def __init__(self, push_h_ft: float = 30.0, pull_h_ft: float = 14.0, u: float = 1.0, pull_s: float = 0.8,
                 delay: float = 1.0, frame_s: float = DEFAULT_FRAME_S):
        _finite("push_h_ft", push_h_ft)
        _finite("pull_h_ft", pull_h_ft)
        _action("u", u)
        _finite("pull_s", pull_s, lo=0.0)
        _action("delay", delay)
        _finite("frame_s", frame_s, positive=True)
        self.push_h_ft, self.pull_h_ft, self.u = push_h_ft, pull_h_ft, u
        self.pull_frames, self.delay = int(round(pull_s / frame_s)), delay
        self.reset(np.random.default_rng(0))

    def reset(self, rng: np.random.Generator) -> None:
        self.pull_start = -1
        self.k = 0

    def act(self, obs: np.ndarray) -> np.ndarray:
        k = self.k
        self.k += 1
        h = obs[_H_AGL] * _H_SCALE
        if self.pull_start < 0 and (h < self.pull_h_ft or obs[_WOW] > 0.5):
            self.pull_start = k
        if self.pull_start >= 0:
            return np.array([self.u if k - self.pull_start < self.pull_frames else 0.0, self.delay])
        return np.array([-self.u if h < self.push_h_ft else 0.0, self.delay])


#: Scripted attacks by name, as the CLI's ``--attack`` knows them.
ATTACKS: dict[str, Callable[..., Policy]] = {
    cls.kind: cls for cls in (Constant, Sine, Chirp, BangBang, Noise, Integrator, Bounce)
}
