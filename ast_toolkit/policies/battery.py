"""The battery: the scripted attacks an engineer flies first, in order, and the one-number
parameterisation that names them.

Before any search, a scenario is flown under a fixed list of scripted attacks (:func:`battery`),
in this order, cheapest to reason about first:

1. no input;
2. a held set-point u = +1, -1, +0.5, -0.5, each from 0, 40, 60, 66, 70, 72, 74 and 76 s;
3. full bang-bang of 1, 2, 3, 5, 10, 25, 50 and 100 frames a half-period, each from 0, 60, 66, 70
   and 74 s;
4. the scripted ``bounce`` and ``integrator`` attacks at their defaults;
5. from each of 100, 60, 50, 40, 30 and 20 ft, the flare and the first contact: a held u = +1 and
   -1, and full square waves of 1, 3, 10, 50, 150 and 300 frames a half-period.

:data:`BATTERY_SIZE` (139) attacks, each at its kind's default MON delay (the largest, for the held,
bang-bang and square-wave attacks). The times of the second and third groups are the default
approach's (its touchdown comes about 78 s in); on a shorter approach the later starts fall after
the touchdown, and the height- and event-triggered attacks of the fifth group still apply.

The ``battery`` parameterisation (:func:`battery_policy`) is one number x in [-1, 1]: attack
number round((x + 1) / 2 (BATTERY_SIZE - 1)), so grid search with ``points = BATTERY_SIZE`` flies
each attack once, in the battery's order (the default portfolio's battery arm). Its policies are
the attacks' own (a ``constant``, ``bangbang``, ``bounce``, ``integrator`` or ``waveform`` spec), so
a trace replays without the parameterisation.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np

from ast_toolkit.policies.base import DEFAULT_FRAME_S, Policy, policy_from_spec

HELD_U = (1.0, -1.0, 0.5, -0.5)
HELD_FROM_S = (0.0, 40.0, 60.0, 66.0, 70.0, 72.0, 74.0, 76.0)
BANGBANG_HALF_PERIODS = (1, 2, 3, 5, 10, 25, 50, 100)
BANGBANG_FROM_S = (0.0, 60.0, 66.0, 70.0, 74.0)
TRIGGERED_HEIGHTS_FT = (100.0, 60.0, 50.0, 40.0, 30.0, 20.0)
SQUARE_HALF_PERIODS = (1, 3, 10, 50, 150, 300)


def battery() -> Iterator[dict[str, Any]]:
    """The battery's attacks, in order, as policy specs (``{"kind": ..., "params": {...}}``)."""
    yield {"kind": "constant", "params": {"u": 0.0}}
    for u in HELD_U:
        for start in HELD_FROM_S:
            yield {"kind": "constant", "params": {"u": u, "start_s": start}}
    for half in BANGBANG_HALF_PERIODS:
        for start in BANGBANG_FROM_S:
            yield {"kind": "bangbang", "params": {"amplitude": 1.0, "half_period_frames": half, "start_s": start}}
    yield {"kind": "bounce", "params": {}}
    yield {"kind": "integrator", "params": {}}
    triggers = [("height", h) for h in TRIGGERED_HEIGHTS_FT] + [("flare", 100.0), ("contact", 100.0)]
    patterns = [[[1.0, 1]], [[-1.0, 1]]] + [[[1.0, n], [-1.0, n]] for n in SQUARE_HALF_PERIODS]
    for trigger, height in triggers:
        for pattern in patterns:
            yield {"kind": "waveform", "params": {"pattern": pattern, "trigger": trigger, "height_ft": height}}


_SPECS = tuple(battery())
BATTERY_SIZE = len(_SPECS)


def battery_attack(spec: dict[str, Any], frame_s: float = DEFAULT_FRAME_S) -> tuple[Policy, dict[str, Any]]:
    """(the policy, its spec as flown) of one of the battery's attacks at the scenario's frame:
    ``frame_s`` is added to the attacks whose kind counts time in frames."""
    params = dict(spec["params"])
    if "frame_s" in policy_from_spec(spec).spec()["params"]:
        params["frame_s"] = frame_s
    flown = {"kind": spec["kind"], "params": params}
    return policy_from_spec(flown), flown


def battery_index(theta: np.ndarray | list[float]) -> int:
    """The attack number of the ``battery`` parameterisation's theta (shape (1,); clipped to [-1, 1])."""
    x = np.asarray(theta, dtype=np.float64)
    if x.shape != (1,):
        raise ValueError(f"a battery vector has 1 entry, got shape {x.shape}")
    return int(round(0.5 * (min(1.0, max(-1.0, float(x[0]))) + 1.0) * (BATTERY_SIZE - 1)))


def battery_policy(theta: np.ndarray | list[float], frame_s: float = DEFAULT_FRAME_S) -> Policy:
    """The battery's attack of theta (see :func:`battery_index`) at the frame ``frame_s``."""
    return battery_attack(_SPECS[battery_index(theta)], frame_s)[0]
