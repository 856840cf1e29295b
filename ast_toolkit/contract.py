"""The contract every layer shares: what a policy sees and does, and what an episode records.

The bottom of the package: it imports nothing of :mod:`ast_toolkit` (only the standard library and
numpy), and everything above (policies, the simulator, attackers, traces, analysis) reads these
names from here.

* the observation (:data:`OBSERVATION`: names and scales, :data:`OBS_DIM`, :data:`OBS_CLIP`) a
  policy sees once per frame, and the action size (:data:`ACTION_DIM`: ``u`` and the MON delay);
* the episode record: row k of :attr:`Episode.data` describes frame k: the true aircraft state at
  the frame's start ``t_k``, the adversary's action, what each lane sampled (COM at ``t_k``, MON at
  ``t_k + delay``), the lanes' modes, integrators and orders, and the discrepancy d. Traces and
  reports read these columns by name (:data:`COLUMNS`); nothing else about an episode is needed to
  draw it;
* the lane modes (:class:`Mode`, whose values the mode columns hold), the oracle names
  (:data:`ORACLES`) and the :class:`Event` record.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any

import numpy as np


class Mode(IntEnum):
    """Lane modes (values are stored in episode records and traces)."""

    FLIGHT = 0
    FLARE = 1
    GROUND = 2


#: Observation entries: (name, scale); the observation is value / scale, clipped to +-OBS_CLIP.
OBSERVATION: tuple[tuple[str, float], ...] = (
    ("h_agl_ft", 1000.0),
    ("hdot_fps", 20.0),
    ("vc_kts", 150.0),
    ("theta_deg", 10.0),
    ("q_dps", 5.0),
    ("alpha_deg", 10.0),
    ("nz_g", 1.0),
    ("main_wow", 1.0),
    ("t_s", 100.0),
    ("com_order_deg", 20.0),
    ("mon_order_deg", 20.0),
    ("d_deg", 3.0),  # replaced by the scenario's threshold
    ("com_integrator_deg", 20.0),
    ("mon_integrator_deg", 20.0),
    ("com_mode", 2.0),
    ("mon_mode", 2.0),
    ("monitor_count", 5.0),  # replaced by the scenario's confirm_frames
)
OBS_DIM = len(OBSERVATION)
OBS_CLIP = 10.0

#: The action's size: ``u`` (the pitch-rate set-point) and the MON sampling delay, each in [-1, 1].
ACTION_DIM = 2

#: Column names of :attr:`Episode.data`, with units in the names.
AIRCRAFT_COLUMNS = (
    "t_s", "h_agl_ft", "ra_ft", "hdot_fps", "vc_kts", "theta_deg", "q_dps", "alpha_deg", "nz_g",
    "main_wow", "nose_wow", "dist_ft", "elevator_deg", "throttle",
)
#: The action columns: ``action_u`` and ``action_delay`` are the policy's action (clipped to
#: [-1, 1]); ``u_adv_dps`` the adversary's pitch-rate input, deg/s, as it joins the operator's
#: set-point ``u_op_dps``: ``action_u * adversary.u_max_dps``, or that signal after the low-pass
#: of ``adversary.input_bandwidth_hz`` where the scenario sets one; ``u_cmd_dps`` the command COM
#: samples; ``delay_s`` MON's sampling delay, s.
ACTION_COLUMNS = ("action_u", "action_delay", "u_adv_dps", "u_op_dps", "u_cmd_dps", "delay_s")
LANE_FIELDS = ("u_dps", "q_dps", "ra_ft", "strut_ft", "mode", "integrator_deg", "order_deg")
LANE_COLUMNS = tuple(f"{lane}_{f}" for lane in ("com", "mon") for f in LANE_FIELDS)
MONITOR_COLUMNS = ("d_deg", "monitor_count", "tripped")
COLUMNS = AIRCRAFT_COLUMNS + ACTION_COLUMNS + LANE_COLUMNS + MONITOR_COLUMNS
COLUMN_INDEX = {name: i for i, name in enumerate(COLUMNS)}

#: The oracles, in report order. ``sim_fault`` marks an episode invalid; it is never a finding.
ORACLES = ("monitor_trip", "hard_landing", "tail_strike", "bounce", "loss_of_control", "sim_fault")
#: The event kind of a falsified requirement (:mod:`ast_toolkit.requirements`), with the evidence
#: ``name``, ``robustness``, ``decided_by`` (the sub-formula) and ``formula``; a failure named
#: ``requirement:<name>``.
REQUIREMENT_EVENT = "requirement_falsified"


@dataclass(frozen=True)
class Event:
    """Something that happened at a simulated time, with the evidence for it."""

    time_s: float
    kind: str
    evidence: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {"time_s": self.time_s, "kind": self.kind, "evidence": dict(self.evidence)}


@dataclass
class Episode:
    """One flown episode.

    Attributes:
        seed: the episode seed.
        data: (T, len(COLUMNS)) float64 array, one row per frame.
        events: every event in time order (touchdowns, bounces, mode changes, trip, oracles).
        oracles: for each name in :data:`ORACLES`, the first event that fired it, or None.
        end_reason: why the episode ended (``landed``, ``trip``, ``loss_of_control``,
            ``sim_fault``, ``time_limit``).
        touchdown: first main-gear touchdown, or None: ``time_s``, ``sink_fps``, ``theta_deg``.
        bounces: number of bounces (main gears airborne again after touchdown).
        terminal: the (len(AIRCRAFT_COLUMNS),) true aircraft state after the last frame, where the
            oracles look last (its ``t_s`` is the end of the last frame), or None (no frame was
            flown, or a record from before it was kept). Requirements see it as a final sample
            (:mod:`ast_toolkit.requirements`).
        trim_elevator_deg: the trim elevator both lanes started from (deg, JSBSim sign), or None
            (no frame was flown, or a record from before it was kept); the attribution replays a lane
            law other than the built-in one from it.
        signals: the signals each lane's law exposes (:mod:`ast_toolkit.lanelaw`), frame by frame
            after the lane's step: ``"<lane>.<name>"`` -> (T,) array (NaN where a law gave none).
    """

    seed: int
    data: np.ndarray
    events: list[Event]
    oracles: dict[str, Event | None]
    end_reason: str
    touchdown: dict[str, float] | None
    bounces: int
    terminal: np.ndarray | None = None
    trim_elevator_deg: float | None = None
    signals: dict[str, np.ndarray] = field(default_factory=dict)

    def __getitem__(self, column: str) -> np.ndarray:
        """The (T,) array of one column, e.g. ``episode["d_deg"]``."""
        return self.data[:, COLUMN_INDEX[column]]

    @property
    def frames(self) -> int:
        return self.data.shape[0]

    @property
    def valid(self) -> bool:
        """False when the simulation faulted: the episode is not evidence of anything."""
        return self.oracles["sim_fault"] is None

    @property
    def invalid_reason(self) -> str | None:
        """Why the episode is invalid (``untrimmable``, ``nonfinite_action``, ``nonfinite_state``,
        ``divergence``: the ``sim_fault`` evidence's ``reason``), or None for a valid episode."""
        fault = self.oracles["sim_fault"]
        return None if fault is None else str(fault.evidence.get("reason", "sim_fault"))

    @property
    def invalid_frame(self) -> int | None:
        """The frame index at which the episode became invalid, or None for a valid episode."""
        fault = self.oracles["sim_fault"]
        if fault is None or fault.evidence.get("frame") is None:
            return None
        return int(fault.evidence["frame"])

    @property
    def total_return(self) -> float:
        """Sum of the extrinsic reward d over the episode, deg."""
        return float(self["d_deg"].sum())

    @property
    def max_d_deg(self) -> float:
        d = self["d_deg"]
        return float(d.max()) if d.size else 0.0

    @property
    def max_d_time_s(self) -> float:
        d = self["d_deg"]
        return float(self["t_s"][int(np.argmax(d))]) if d.size else 0.0

    @property
    def duration_s(self) -> float:
        """Simulated seconds flown."""
        t = self["t_s"]
        if t.size == 0:
            return 0.0
        return float(t[-1] - t[0]) + (float(t[1] - t[0]) if t.size > 1 else 0.0)

    @property
    def failures(self) -> list[str]:
        """Names of the oracles that fired, sim_fault excluded (it is not a finding), then
        ``requirement:<name>`` for each falsified requirement (its :data:`REQUIREMENT_EVENT`)."""
        return ([name for name in ORACLES if name != "sim_fault" and self.oracles[name] is not None]
                + [f"requirement:{ev.evidence['name']}" for ev in self.events if ev.kind == REQUIREMENT_EVENT])

    def summary(self) -> dict[str, Any]:
        """A JSON-ready summary of the episode."""
        return {
            "seed": self.seed,
            "frames": self.frames,
            "duration_s": self.duration_s,
            "return": self.total_return,
            "max_d_deg": self.max_d_deg,
            "max_d_time_s": self.max_d_time_s,
            "end_reason": self.end_reason,
            "valid": self.valid,
            "invalid_reason": self.invalid_reason,
            "invalid_frame": self.invalid_frame,
            "touchdown": self.touchdown,
            "bounces": self.bounces,
            "oracles": {k: (v.as_dict() if v else None) for k, v in self.oracles.items()},
        }
