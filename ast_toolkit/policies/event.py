"""Event-timed candidates: signals that start at events seen in the observation, not at fixed times.

A signal of time (``fourier``, ``tone``) cannot say "pull 0.3 s after the contact": in dispersed
episodes the contact comes at a different time in each. :class:`EventPolicy` holds a few *phases*;
each waits for its trigger in the observation, then, ``offset_s`` later, holds ``u`` for
``duration_s``. The MON delay is held at ``delay`` the whole episode.

Triggers (:data:`TRIGGERS`), each firing once per episode, at the first frame whose observation
shows it (the observation of frame k is the state at ``t_k`` and the lanes' modes after frame k-1):

* ``height``: the height of the centre of gravity above the runway ``h_agl_ft`` is below the
  phase's ``height_ft``;
* ``flare``: COM's mode is FLARE (flare entry);
* ``contact``: the main gears are on the ground (``main_wow``: the first main-gear contact);
* ``com_mode`` / ``mon_mode``: that lane's mode differs from the previous frame's, on or after the
  first frame below ``height_ft`` (so a low ``height_ft`` skips the flare entry and waits for GROUND,
  or for a bounce back to FLARE).

``height_ft`` is read by ``height``, ``com_mode`` and ``mon_mode`` only. Priority: the phase that
started last owns the command from its start, until its own duration ends (then u = 0); an earlier
phase is cut off by a later one's start (a push "until the pull"); two starting at the same frame:
the later in the list. Before any phase starts u = 0.

The parameterisation ``event`` (:func:`event_parameterisation`) maps theta in [-1, 1]^11 onto two
phases and the delay, so grid search, CMA-ES, MAP-Elites or CEM can search it. Per phase, five
coordinates x in [-1, 1]:

=========  ========================================================================================
trigger    5 equal bins: [-1, -0.6) height, [-0.6, -0.2) flare, [-0.2, 0.2) contact,
           [0.2, 0.6) com_mode, [0.6, 1] mon_mode
height_ft  50 (x + 1): 0 to 100 ft
offset_s   1.5 (x + 1): 0 to 3 s after the trigger
u          x: the action u (times ``adversary.u_max_dps``, deg/s, in the simulator)
duration   2 (x + 1): 0 to 4 s
=========  ========================================================================================

theta = [phase 1 (5), phase 2 (5), delay], delay = x (the action's delay: -1 no MON delay, +1
``fcc.max_delay_s``). The scripted ``bounce`` attack is :data:`BOUNCE_THETA`: a push of -1 below
30 ft, a pull of +1 below 14 ft for 0.8 s, the largest delay. Time counts in frames of the
scenario's ``fcc.frame_s`` (offsets and durations are rounded to whole frames).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ast_toolkit.contract import OBSERVATION, Mode
from ast_toolkit.policies.base import DEFAULT_FRAME_S, Policy

#: The trigger kinds, in the order of the bins of a phase's trigger coordinate.
TRIGGERS = ("height", "flare", "contact", "com_mode", "mon_mode")
#: Top of a trigger height, ft; of an offset after the trigger, s; of a phase's duration, s.
HEIGHT_MAX_FT = 100.0
OFFSET_MAX_S = 3.0
DURATION_MAX_S = 4.0
#: Coordinates of one phase in theta, and the phases of the ``event`` parameterisation.
PHASE_DIM = 5
PHASES = 2
EVENT_DIM = PHASES * PHASE_DIM + 1

_NAMES = [n for n, _ in OBSERVATION]
_SCALE = dict(OBSERVATION)
_H, _WOW, _COM, _MON = (_NAMES.index(n) for n in ("h_agl_ft", "main_wow", "com_mode", "mon_mode"))
_PHASE_KEYS = ("trigger", "height_ft", "offset_s", "u", "duration_s")


def number_in_range(where: str, value: Any, lo: float, hi: float) -> float:
    """``value`` as a float when it is a finite number in [lo, hi]; else a ValueError naming ``where``."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(f"{where}={value!r}: must be a finite number")
    if not lo <= value <= hi:
        raise ValueError(f"{where}={value!r}: must be between {lo:g} and {hi:g}")
    return float(value)


def _phase(i: int, phase: Any) -> dict[str, Any]:
    """Phase ``i`` checked: a dict of exactly :data:`_PHASE_KEYS` in range; else a ValueError."""
    if not isinstance(phase, dict) or set(phase) != set(_PHASE_KEYS):
        raise ValueError(f"phases[{i}] must be a table of {', '.join(_PHASE_KEYS)}")
    if phase["trigger"] not in TRIGGERS:
        raise ValueError(f"phases[{i}].trigger={phase['trigger']!r}: must be one of {', '.join(TRIGGERS)}")
    return {
        "trigger": phase["trigger"],
        "height_ft": number_in_range(f"phases[{i}].height_ft", phase["height_ft"], 0.0, HEIGHT_MAX_FT),
        "offset_s": number_in_range(f"phases[{i}].offset_s", phase["offset_s"], 0.0, OFFSET_MAX_S),
        "u": number_in_range(f"phases[{i}].u", phase["u"], -1.0, 1.0),
        "duration_s": number_in_range(f"phases[{i}].duration_s", phase["duration_s"], 0.0, DURATION_MAX_S),
    }


class EventPolicy(Policy):
    """Phases that start at events of the observation (see the module docstring).

    Args:
        phases: each ``{"trigger": one of TRIGGERS, "height_ft": 0-100 ft, "offset_s": 0-3 s,
            "u": action u in [-1, 1], "duration_s": 0-4 s}``.
        delay: the action's MON delay, held the whole episode, in [-1, 1].
        frame_s: the scenario's frame period, s.

    Raises:
        ValueError: a phase or value out of its range.
    """

    kind = "event"

    def __init__(self, phases: list[dict[str, Any]], delay: float = 1.0, frame_s: float = DEFAULT_FRAME_S):
        if not isinstance(phases, list) or not phases:
            raise ValueError("phases must be a non-empty list")
        self.phases = [_phase(i, p) for i, p in enumerate(phases)]
        self.delay = number_in_range("delay", delay, -1.0, 1.0)
        number_in_range("frame_s", frame_s, 1e-6, 1.0)
        self.frame_s = frame_s
        self._kind = [TRIGGERS.index(p["trigger"]) for p in self.phases]
        self._height = [p["height_ft"] for p in self.phases]
        self._offset = [int(round(p["offset_s"] / frame_s)) for p in self.phases]
        self._frames = [int(round(p["duration_s"] / frame_s)) for p in self.phases]
        self._u = [p["u"] for p in self.phases]
        self.reset(np.random.default_rng(0))

    def reset(self, rng: np.random.Generator) -> None:
        n = len(self.phases)
        self.k = 0
        self.trigger_frame = [-1] * n  # the frame each phase's trigger fired, -1 before
        self.start_frame = [-1] * n
        self._armed = [False] * n  # below height_ft seen (the mode-change triggers)
        self._modes: tuple[int, int] | None = None

    def _fired(self, i: int, h_ft: float, wow: bool, modes: tuple[int, int]) -> bool:
        kind = self._kind[i]
        if kind == 1:
            return modes[0] == Mode.FLARE
        if kind == 2:
            return wow
        if h_ft < self._height[i]:
            self._armed[i] = True
        if kind == 0:
            return self._armed[i]
        lane = kind - 3  # 0 COM, 1 MON
        return self._armed[i] and self._modes is not None and modes[lane] != self._modes[lane]

    def act(self, obs: np.ndarray) -> np.ndarray:
        k = self.k
        self.k += 1
        h_ft = float(obs[_H]) * _SCALE["h_agl_ft"]
        wow = float(obs[_WOW]) > 0.5
        modes = (int(round(float(obs[_COM]) * _SCALE["com_mode"])), int(round(float(obs[_MON]) * _SCALE["mon_mode"])))
        owner = -1
        for i in range(len(self.phases)):
            if self.trigger_frame[i] < 0 and self._fired(i, h_ft, wow, modes):
                self.trigger_frame[i] = k
                self.start_frame[i] = k + self._offset[i]
            s = self.start_frame[i]
            if 0 <= s <= k and (owner < 0 or s >= self.start_frame[owner]):
                owner = i
        self._modes = modes
        u = 0.0
        if owner >= 0 and k - self.start_frame[owner] < self._frames[owner]:
            u = self._u[owner]
        return np.array([u, self.delay])


def decode(theta: np.ndarray | list[float]) -> tuple[list[dict[str, Any]], float]:
    """The phases and the delay of an ``event`` vector theta (values beyond [-1, 1] are clipped).

    Args:
        theta: (EVENT_DIM,) = [trigger, height, offset, u, duration] per phase, then the delay.

    Returns:
        (phases, delay) as :class:`EventPolicy` takes them (units: ft, s, action units).
    """
    x = np.clip(np.asarray(theta, dtype=np.float64), -1.0, 1.0)
    if x.shape != (EVENT_DIM,):
        raise ValueError(f"an event vector has {EVENT_DIM} entries, got shape {x.shape}")
    phases = []
    for p in range(PHASES):
        trig, h, off, u, dur = (float(v) for v in x[p * PHASE_DIM:(p + 1) * PHASE_DIM])
        phases.append({
            "trigger": TRIGGERS[min(len(TRIGGERS) - 1, int(0.5 * (trig + 1.0) * len(TRIGGERS)))],
            "height_ft": 0.5 * HEIGHT_MAX_FT * (h + 1.0),
            "offset_s": 0.5 * OFFSET_MAX_S * (off + 1.0),
            "u": u,
            "duration_s": 0.5 * DURATION_MAX_S * (dur + 1.0),
        })
    return phases, float(x[-1])


def event_policy(theta: np.ndarray | list[float], frame_s: float = DEFAULT_FRAME_S) -> EventPolicy:
    """The :class:`EventPolicy` of an ``event`` vector theta (see :func:`decode`)."""
    phases, delay = decode(theta)
    return EventPolicy(phases, delay=delay, frame_s=frame_s)


#: The scripted ``bounce`` attack's defaults as an event vector: push -1 below 30 ft (until the
#: pull), pull +1 below 14 ft for 0.8 s, the largest MON delay.
BOUNCE_THETA = (-0.8, -0.4, -1.0, -1.0, 1.0, -0.8, -0.72, -1.0, 1.0, -0.6, 1.0)
