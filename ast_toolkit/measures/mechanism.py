"""Name a failure by its mechanism: by its root cause, from a counterfactual replay of the lanes.

A monitor trip is named by :func:`ast_toolkit.measures.attribution.attribute`: MON's lane is re-run over the
trip's window with one of COM's factors in place of its own at a time (its samples of u, of q, of
the radio altitude and strut; its integrator; its mode sequence; each lane parameter the two lanes
do not share), and the factor that removes the most of d is the cause. Its mechanism:

* ``high-frequency input``: COM's u or q samples remove it (sampling skew on the proportional path);
* ``integrator drift``: COM's integrator at the window's start removes it;
* ``landing bounce / mode mismatch``: COM's mode sequence, or its radio-altitude and strut samples;
* ``dissimilar lanes: <name>``: a lane parameter the two lanes do not share (COM's value in MON's place);
* ``other``: no factor removes a quarter of d.

:class:`Finding` carries the name, the top factor's key (``cause``) and the one-line text of the top
causes with their shares (``causes``), and, as evidence, the per-frame facts at the trip of
:mod:`ast_toolkit.measures.facts` (``trip_*`` columns of ``episodes.csv``).

The **rules** on those facts (:func:`decide`) are the fallback, for a run folder written before the
attribution columns, whose table holds the facts only: applied in this order, the first that holds
names the trip:

1. ``landing bounce / mode mismatch``: in the window of ``air_debounce_frames + confirm_frames``
   frames up to the trip, the lanes were in different modes on some frame, or the main gears'
   weight on wheels changed;
2. ``high-frequency input``: the command u changed by more than half of ``adversary.u_max_dps``
   per frame (median over the 10 frames up to the trip) and the integrators account for less than a
   quarter of d at the trip;
3. ``integrator drift``: the integrators' gap is at least 60 % of d at the trip;
4. ``other``.

A failure without a trip (hard landing, tail strike, bounce, loss of control alone) is
``other: <oracle>``, the oracle that fired first (ties in the order of ``ORACLES``). A trip is named
from a trace or an Episode (:func:`classify`) or from the episodes table (:func:`classify_row`,
which reads the ``mechanism``, ``cause`` and ``causes`` columns the campaign writes for every
tripped episode); both give the same Finding for the same episode. An invalid episode
(``sim_fault``) is never a finding: :func:`classify_row` gives None for it.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ast_toolkit.lanelaw import LawError
from ast_toolkit.measures.attribution import (
    BOUNCE,
    HIGH_FREQUENCY,
    INTEGRATOR,
    OTHER,
    ReplayMismatch,
    attribute,
)
from ast_toolkit.measures.facts import ATTRIBUTION_COLUMNS, TripFacts, facts_from_row, trip_facts
from ast_toolkit.scenario import Scenario

#: The named mechanisms (a parameter cause is ``dissimilar lanes: <name>``, :data:`ast_toolkit.measures.attribution.DISSIMILAR`).
MECHANISMS = (HIGH_FREQUENCY, INTEGRATOR, BOUNCE, OTHER)
__all__ = ["ATTRIBUTION_COLUMNS", "BOUNCE", "FAILURE_ORACLES", "HIGH_FREQUENCY", "INTEGRATOR", "MECHANISMS", "OTHER",
           "Finding", "MissingFacts", "attribution_row", "classify", "classify_row", "decide", "first_failure",
           "name_trip", "row_failed", "row_times"]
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
        evidence: the facts at the trip (``d_deg``, ``integrator_gap_deg``, ``median_du_dps``,
            ``modes_differ``, ``wow_changed``, ``time_s``); empty without a trip.
        cause: the top factor of the trip's attribution (``sample:u``, ``state:integrator``,
            ``modes``, ``param:rate_limit_dps``, ...); None where the trip was named by the rules
            (a run folder without the attribution columns) or there is no trip.
        causes: the attribution's one line, the top causes with their shares of d; empty with
            ``cause`` None.
    """

    mechanism: str
    oracle: str
    time_s: float
    trip_frame: int | None
    evidence: dict[str, float]
    cause: str | None = None
    causes: str = ""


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
             scenario: Scenario, named: tuple[str, str | None, str] | None = None) -> Finding:
    """The Finding of ``oracle``; a trip is named ``named`` = (mechanism, cause, causes) when given,
    else by the rules on ``facts``."""
    t = float(times_s[oracle])
    if oracle != "monitor_trip" or facts is None:
        return Finding(f"{OTHER}: {oracle}", oracle, t, None, {})
    evidence = {"d_deg": facts.d_deg, "integrator_gap_deg": facts.integrator_gap_deg,
                "median_du_dps": facts.median_du_dps, "modes_differ": float(facts.modes_differ),
                "wow_changed": float(facts.wow_changed), "time_s": t}
    if named is None:
        return Finding(decide(facts, scenario), oracle, t, facts.frame, evidence)
    mechanism, cause, causes = named
    return Finding(mechanism, oracle, t, facts.frame, evidence, cause, causes)


def attribution_row(column: Callable[[str], np.ndarray], trip_time_s: float | None,
                    scenario: Scenario, trim_elevator_deg: float | None = None) -> dict[str, str | None]:
    """The :data:`ATTRIBUTION_COLUMNS` of one episode: its trip's mechanism, top factor and causes'
    text (:func:`ast_toolkit.measures.attribution.attribute`), or None each without a trip. A trip whose
    lanes do not replay (:class:`~ast_toolkit.measures.attribution.ReplayMismatch`, not seen with the
    simulator's own episodes) is named by the rules, with an empty cause and the reason as text.
    ``trim_elevator_deg`` is the episode's (:attr:`~ast_toolkit.contract.Episode.trim_elevator_deg`)."""
    if trip_time_s is None:
        return dict.fromkeys(ATTRIBUTION_COLUMNS)
    mechanism, cause, causes = name_trip(column, trip_time_s, scenario, trim_elevator_deg)
    return {"mechanism": mechanism, "cause": cause or "", "causes": causes}


def name_trip(column: Callable[[str], np.ndarray], trip_time_s: float,
              scenario: Scenario, trim_elevator_deg: float | None = None) -> tuple[str, str | None, str]:
    """(mechanism, cause, causes) of a trip at ``trip_time_s`` (s): its attribution, or the rules on
    its facts with cause None where the lanes do not replay."""
    try:
        a = attribute(column, trip_time_s, scenario, trim_elevator_deg)
    except (ReplayMismatch, LawError) as err:
        return decide(trip_facts(column, trip_time_s, scenario), scenario), None, f"not attributed: {err}"
    return a.mechanism, a.cause, a.text


def classify(column: Callable[[str], np.ndarray], events: list, scenario: Scenario,
             trim_elevator_deg: float | None = None) -> Finding:
    """The mechanism of a failing episode, from its per-frame data.

    Args:
        column: ``column(name) -> (T,) array`` of the episode's data (a trace or an Episode).
        events: the episode's events (objects with ``time_s``, ``kind``, ``evidence``).
        scenario: the episode's scenario.
        trim_elevator_deg: the trim elevator its lanes started from (the attribution of a lane law
            other than the built-in one replays from it).

    A trip takes precedence over the other oracles (it is the monitor's failure the rules explain).
    An episode with no failure is ``other`` with oracle ``""``.
    """
    times: dict[str, float | None] = dict.fromkeys(FAILURE_ORACLES)
    for e in events:
        if e.kind in times and times[e.kind] is None:
            times[e.kind] = float(e.time_s)
    if times["monitor_trip"] is not None:
        t = times["monitor_trip"]
        return _finding("monitor_trip", times, trip_facts(column, t, scenario), scenario,
                        name_trip(column, t, scenario, trim_elevator_deg))
    oracle = first_failure(times)
    if oracle is None:
        return Finding(OTHER, "", 0.0, None, {})
    return _finding(oracle, times, None, scenario)


def row_times(row: Mapping[str, Any]) -> dict[str, float | None]:
    """The failure oracles' times (s, None when it did not fire) of an episodes-table row."""
    return {o: (float(row[f"{o}_s"]) if row.get(f"{o}_s") not in (None, "") else None) for o in FAILURE_ORACLES}


def row_failed(row: Mapping[str, Any]) -> bool:
    """Whether an episodes-table row is a finding: a valid episode in which a failure oracle fired."""
    return row.valid and any(t is not None for t in row_times(row).values())


def classify_row(row: Mapping[str, Any], scenario: Scenario) -> Finding | None:
    """The mechanism of an episodes-table row, from the attribution and the facts the table records.

    Returns None for a row that is no finding (invalid, or no failure oracle fired). A trip is
    named by the row's ``mechanism``, ``cause`` and ``causes``; in a run folder written before those
    columns, by the rules on its ``trip_*`` facts (:attr:`Finding.cause` None: a caller with the
    episode's trace may prefer :func:`classify` on it). A trip whose facts the table does not hold
    (a run folder written before the ``trip_*`` columns) raises :class:`MissingFacts`, so the caller
    can turn to the episode's trace.
    """
    if not row_failed(row):
        return None
    times = row_times(row)
    if times["monitor_trip"] is not None:
        facts = facts_from_row(row, times["monitor_trip"], scenario)
        if facts is None:
            raise MissingFacts(f"episode {row.get('episode')}: the episodes table holds no trip facts")
        named = None
        if row.get("mechanism") not in (None, ""):
            named = (str(row["mechanism"]), str(row.get("cause") or "") or None, str(row.get("causes") or ""))
        return _finding("monitor_trip", times, facts, scenario, named)
    return _finding(first_failure(times), times, None, scenario)


class MissingFacts(LookupError):
    """An episodes-table row of a trip without the ``trip_*`` columns (an older run folder)."""
