"""Flying the battery (:mod:`ast_toolkit.policies.battery`: the scripted attacks an engineer flies
first, in order) on one scenario.

:func:`fly_battery` flies them on one episode seed until the first monitor trip (or all of them),
and keeps the best *sustained* d: the largest d held for ``monitor.confirm_frames`` frames in a row,
the figure a mutant that never trips is recorded with. The mutation benchmark's held-out entries
record their evidence from it (``ast-toolkit bench battery SCENARIO``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ast_toolkit.policies.battery import battery, battery_attack
from ast_toolkit.scenario import Scenario
from ast_toolkit.sim.core import rollout

__all__ = ["BatteryResult", "battery", "fly_battery", "sustained"]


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
        policy, flown_spec = battery_attack(spec, scenario.fcc.frame_s)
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
