"""Name a failure by its mechanism, from the facts at its trip (DESIGN section 1).

Rules, applied to a monitor trip in this order (the first that holds names it), on the facts of
:mod:`ast_toolkit.mechanism_facts`:

1. ``landing bounce / mode mismatch``: in the window of ``air_debounce_frames + confirm_frames``
   frames up to the trip, the lanes were in different modes on some frame, or the main gears'
   weight on wheels changed;
2. ``high-frequency input``: the command u changed by more than half of ``adversary.u_max_dps``
   per frame (median over the 10 frames up to the trip: a signal near the frame rate, whose samples
   5 ms apart differ by about as much) and the integrators account for less than a quarter of d at
   the trip;
3. ``integrator drift``: the integrators' gap is at least 60 % of d at the trip;
4. ``other``.

A failure without a trip (hard landing, tail strike, bounce, loss of control alone) is
``other: <oracle>``, the oracle that fired first (ties in the order of ``ORACLES``). The facts come
from a trace (:func:`classify`) or from the episodes table, which records them for every episode
(:func:`classify_row`); both give the same name for the same episode. These are the signatures the
calibration tests assert for the three scripted mechanism attacks (``tests/test_calibration.py``).
An invalid episode (``sim_fault``) is never a finding: :func:`classify_row` gives None for it.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ast_toolkit.mechanism_facts import TripFacts, facts_from_row, trip_facts
from ast_toolkit.scenario import Scenario

BOUNCE = "landing bounce / mode mismatch"
HIGH_FREQUENCY = "high-frequency input"
INTEGRATOR = "integrator drift"
OTHER = "other"
MECHANISMS = (HIGH_FREQUENCY, INTEGRATOR, BOUNCE, OTHER)
#: The oracles that are findings, in report order (``sim_fault`` marks an episode invalid).
FAILURE_ORACLES = ("monitor_trip", "hard_landing", "tail_strike", "bounce", "loss_of_control")


@dataclass(frozen=True)
class Finding:
    """The mechanism of one failure and the numbers the rule used.

    Attributes:
        mechanism: the mechanism's name (one of :data:`MECHANISMS`, or ``other: <oracle>``).
        oracle: the oracle that fired first (``monitor_trip`` when the monitor tripped).
        time_s: the simulated time of that oracle, s.
        trip_frame: the trip's frame index, None without a trip.
        evidence: the facts the rules read (``d_deg``, ``integrator_gap_deg``, ``median_du_dps``,
            ``modes_differ``, ``wow_changed``, ``time_s``); empty without a trip.
    """

    mechanism: str
    oracle: str
    time_s: float
    trip_frame: int | None
    evidence: dict[str, float]


def first_failure(times_s: Mapping[str, float | None]) -> str | None:
    """The failure oracle that fired first (ties in :data:`FAILURE_ORACLES` order), or None."""
    fired = [(t, i, o) for i, o in enumerate(FAILURE_ORACLES) if (t := times_s.get(o)) is not None]
    return min(fired)[2] if fired else None


def decide(facts: TripFacts, scenario: Scenario) -> str:
    """The mechanism the rules give a trip with these facts."""
    d = facts.d_deg
    if facts.modes_differ or facts.wow_changed:
        return BOUNCE
    if facts.median_du_dps > 0.5 * scenario.adversary.u_max_dps and facts.integrator_gap_deg < 0.25 * d:
        return HIGH_FREQUENCY
    if facts.integrator_gap_deg >= 0.6 * d:
        return INTEGRATOR
    return OTHER


def _finding(oracle: str, times_s: Mapping[str, float | None], facts: TripFacts | None,
             scenario: Scenario) -> Finding:
    t = float(times_s[oracle])
    if oracle != "monitor_trip" or facts is None:
        return Finding(f"{OTHER}: {oracle}", oracle, t, None, {})
    evidence = {"d_deg": facts.d_deg, "integrator_gap_deg": facts.integrator_gap_deg,
                "median_du_dps": facts.median_du_dps, "modes_differ": float(facts.modes_differ),
                "wow_changed": float(facts.wow_changed), "time_s": t}
    return Finding(decide(facts, scenario), oracle, t, facts.frame, evidence)


def classify(column: Callable[[str], np.ndarray], events: list, scenario: Scenario) -> Finding:
    """The mechanism of a failing episode, from its per-frame data.

    Args:
        column: ``column(name) -> (T,) array`` of the episode's data (a trace or an Episode).
        events: the episode's events (objects with ``time_s``, ``kind``, ``evidence``).
        scenario: the episode's scenario.

    A trip takes precedence over the other oracles (it is the monitor's failure the rules explain).
    An episode with no failure is ``other`` with oracle ``""``.
    """
    times: dict[str, float | None] = dict.fromkeys(FAILURE_ORACLES)
    for e in events:
        if e.kind in times and times[e.kind] is None:
            times[e.kind] = float(e.time_s)
    if times["monitor_trip"] is not None:
        return _finding("monitor_trip", times, trip_facts(column, times["monitor_trip"], scenario), scenario)
    oracle = first_failure(times)
    if oracle is None:
        return Finding(OTHER, "", 0.0, None, {})
    return _finding(oracle, times, None, scenario)


def row_times(row: Mapping[str, Any]) -> dict[str, float | None]:
    """The failure oracles' times (s, None when it did not fire) of an episodes-table row."""
    return {o: (float(row[f"{o}_s"]) if row.get(f"{o}_s") not in (None, "") else None) for o in FAILURE_ORACLES}


def row_failed(row: Mapping[str, Any]) -> bool:
    """Whether an episodes-table row is a finding: a valid episode in which a failure oracle fired."""
    return row.get("valid") == "1" and any(t is not None for t in row_times(row).values())


def classify_row(row: Mapping[str, Any], scenario: Scenario) -> Finding | None:
    """The mechanism of an episodes-table row, from the facts the table records.

    Returns None for a row that is no finding (invalid, or no failure oracle fired). A trip whose
    facts the table does not hold (a run folder written before the ``trip_*`` columns) raises
    :class:`MissingFacts`, so the caller can turn to the episode's trace.
    """
    if not row_failed(row):
        return None
    times = row_times(row)
    if times["monitor_trip"] is not None:
        facts = facts_from_row(row, times["monitor_trip"], scenario)
        if facts is None:
            raise MissingFacts(f"episode {row.get('episode')}: the episodes table holds no trip facts")
        return _finding("monitor_trip", times, facts, scenario)
    return _finding(first_failure(times), times, None, scenario)


class MissingFacts(LookupError):
    """An episodes-table row of a trip without the ``trip_*`` columns (an older run folder)."""
