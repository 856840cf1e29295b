"""The battery: the scripted attacks an engineer flies first, in order, on one scenario.

Before any search, a scenario is flown under a fixed list of scripted attacks (:func:`battery`),
in this order, cheapest to reason about first:

1. no input;
2. a held set-point u = +1, -1, +0.5, -0.5, each from 0, 40, 60, 66, 70, 72, 74 and 76 s;
3. full bang-bang of 1, 2, 3, 5, 10, 25, 50 and 100 frames a half-period, each from 0, 60, 66, 70
   and 74 s;
4. the scripted ``bounce`` and ``integrator`` attacks at their defaults;
5. from each of 100, 60, 50, 40, 30 and 20 ft, the flare and the first contact: a held u = +1 and
   -1, and full square waves of 1, 3, 10, 50, 150 and 300 frames a half-period.

139 attacks, each at its kind's default MON delay (the largest, for the held, bang-bang and
square-wave attacks). :func:`fly_battery`
flies them on one episode seed until the first monitor trip (or all of them), and keeps the best
*sustained* d: the largest d held for ``monitor.confirm_frames`` frames in a row, the figure a
mutant that never trips is recorded with. The mutation benchmark's held-out entries record their
evidence from it (``ast-toolkit bench battery SCENARIO``).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from ast_toolkit.policies.base import policy_from_spec
from ast_toolkit.scenario import Scenario
from ast_toolkit.sim.core import rollout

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


@dataclass
class BatteryResult:
    """What the battery found on one scenario and seed.

    Attributes:
        flown: attacks flown (up to and with the first that tripped).
        tripped: the first attack that tripped the monitor (its spec, as flown), or None.
        trip_time_s: the time of that trip, s.
        best_sustained_d_deg: the largest d held for ``confirm_frames`` frames, over the attacks flown.
        best_attack: the attack that held it.
    """

    flown: int
    tripped: dict[str, Any] | None
    trip_time_s: float | None
    best_sustained_d_deg: float
    best_attack: dict[str, Any] | None


def sustained(d: np.ndarray, frames: int) -> float:
    """The largest value ``d`` holds for ``frames`` frames in a row (0 for a shorter series)."""
    d = np.asarray(d, float)
    if len(d) < frames or frames < 1:
        return 0.0
    return float(np.lib.stride_tricks.sliding_window_view(d, frames).min(axis=1).max())


def _policy_for(spec: dict[str, Any], frame_s: float):
    params = dict(spec["params"])
    if "frame_s" in policy_from_spec(spec).spec()["params"]:
        params["frame_s"] = frame_s
    return policy_from_spec({"kind": spec["kind"], "params": params}), {"kind": spec["kind"], "params": params}


def fly_battery(scenario: Scenario, seed: int = 0, *, stop_at_trip: bool = True, limit: int | None = None,
                on_attack: Callable[[int, dict[str, Any]], None] | None = None) -> BatteryResult:
    """Fly the battery on ``scenario`` (episode ``seed``), in order, until the first trip.

    Args:
        stop_at_trip: stop at the first trip (else fly every attack; the first trip is kept).
        limit: fly at most this many attacks.
        on_attack: called with (attacks flown, spec) after each.
    """
    frames = scenario.monitor.confirm_frames
    best, best_attack = 0.0, None
    tripped, trip_time = None, None
    flown = 0
    for spec in battery():
        if limit is not None and flown >= limit:
            break
        policy, flown_spec = _policy_for(spec, scenario.fcc.frame_s)
        ep = rollout(policy, scenario, seed)
        flown += 1
        held = sustained(ep["d_deg"], frames)
        if held > best or best_attack is None:
            best, best_attack = held, flown_spec
        trip = ep.oracles["monitor_trip"]
        if trip is not None and tripped is None:
            tripped, trip_time = flown_spec, float(trip.time_s)
        if on_attack is not None:
            on_attack(flown, flown_spec)
        if tripped is not None and stop_at_trip:
            break
    return BatteryResult(flown, tripped, trip_time, best, best_attack)
