"""The per-frame facts the mechanism rules read at a monitor trip, from an episode's columns.

Pure numpy on an episode's data, read by column name: the campaign records these facts for every
episode (the ``trip_*`` columns of ``episodes.csv``), and the analysis reads them back from the
table or computes them from a trace, so every failing episode is named by the same rules
(:mod:`ast_toolkit.measures.mechanism`) whether it was traced or not. The facts are the evidence
beside a trip's root-cause attribution (:mod:`ast_toolkit.measures.attribution`), and what the rules name a
trip by in a run folder written before the attribution columns. This module imports neither
the simulator nor the analysis.

The facts, at the trip's frame k (``round(trip time / fcc.frame_s)``):

* ``trip_d_deg``: d at frame k, deg;
* ``trip_integrator_gap_deg``: |I_COM - I_MON| at frame k, deg;
* ``trip_median_du_dps``: median |change of u_cmd| per frame over the 10 frames up to k, deg/s;
* ``trip_modes_differ``: 1 if the lanes ran different modes on some frame of the window of
  ``air_debounce_frames + confirm_frames`` frames up to k, else 0;
* ``trip_wow_changed``: 1 if the main gears' weight on wheels changed in that window, else 0.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ast_toolkit.runfolder.schema import ATTRIBUTION_COLUMNS, FACT_COLUMNS  # noqa: F401 (the schema's)
from ast_toolkit.scenario import Scenario

#: Frames of u before the trip whose changes are compared (the median of 10 changes).
DU_FRAMES = 10


@dataclass(frozen=True)
class TripFacts:
    """The facts at one trip (see the module docstring); ``frame`` is the trip's frame index."""

    frame: int
    d_deg: float
    integrator_gap_deg: float
    median_du_dps: float
    modes_differ: bool
    wow_changed: bool

    def row(self) -> dict[str, float | int]:
        """The facts as episodes-table values, keyed by :data:`FACT_COLUMNS`."""
        return dict(zip(FACT_COLUMNS, (self.d_deg, self.integrator_gap_deg, self.median_du_dps,
                                       int(self.modes_differ), int(self.wow_changed)), strict=True))


def window_frames(scenario: Scenario) -> int:
    """Frames before the trip searched for a mode mismatch or a weight-on-wheels change."""
    return scenario.fcc.lane.air_debounce_frames + scenario.monitor.confirm_frames


def trip_frame(trip_time_s: float, frame_s: float, frames: int) -> int:
    """The frame index of a trip at ``trip_time_s`` (s) in an episode of ``frames`` frames."""
    return min(int(round(trip_time_s / frame_s)), frames - 1)


def trip_facts(column: Callable[[str], np.ndarray], trip_time_s: float, scenario: Scenario) -> TripFacts:
    """The facts at a trip at ``trip_time_s`` (s).

    Args:
        column: ``column(name) -> (T,) array`` of the episode's data (an Episode's or a trace's
            ``__getitem__``), with the columns of :data:`ast_toolkit.contract.COLUMNS`.
        trip_time_s: the time of the monitor-trip event, s.
        scenario: the episode's scenario (frame length, debounce and confirmation frames).
    """
    d = column("d_deg")
    k = trip_frame(trip_time_s, scenario.fcc.frame_s, len(d))
    gap = abs(float(column("com_integrator_deg")[k]) - float(column("mon_integrator_deg")[k]))
    window = slice(max(0, k - window_frames(scenario)), k + 1)
    modes_differ = bool(np.any(column("com_mode")[window] != column("mon_mode")[window]))
    wow_changed = bool(np.any(np.diff(column("main_wow")[window]) != 0.0))
    u = column("u_cmd_dps")[max(0, k - DU_FRAMES): k + 1]
    du = float(np.median(np.abs(np.diff(u)))) if len(u) > 1 else 0.0
    return TripFacts(k, float(d[k]), gap, du, modes_differ, wow_changed)


def episode_fact_row(column: Callable[[str], np.ndarray], trip_time_s: float | None,
                     scenario: Scenario) -> dict[str, float | int | None]:
    """The :data:`FACT_COLUMNS` of one episode: the trip's facts, or None each without a trip."""
    if trip_time_s is None:
        return dict.fromkeys(FACT_COLUMNS)
    return trip_facts(column, trip_time_s, scenario).row()


def facts_from_row(row: Mapping[str, Any], trip_time_s: float, scenario: Scenario) -> TripFacts | None:
    """The facts an episodes-table row records, or None when the table has no such columns
    (run folders written before them) or the row none (an episode that did not trip)."""
    if any(row.get(c) in (None, "") for c in FACT_COLUMNS):
        return None
    frame = int(round(trip_time_s / scenario.fcc.frame_s))
    if row.get("duration_s") not in (None, ""):
        frame = min(frame, int(round(float(row["duration_s"]) / scenario.fcc.frame_s)) - 1)
    return TripFacts(
        frame=frame,
        d_deg=float(row["trip_d_deg"]),
        integrator_gap_deg=float(row["trip_integrator_gap_deg"]),
        median_du_dps=float(row["trip_median_du_dps"]),
        modes_differ=float(row["trip_modes_differ"]) != 0.0,
        wow_changed=float(row["trip_wow_changed"]) != 0.0,
    )
