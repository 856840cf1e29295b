"""The oracles: the true aircraft state in, the evidence out (None: the oracle did not fire).

Each oracle is a pure function of :class:`AircraftState` (and of the scenario's ``[oracles]``
limits), so that it can be tested on a hand-made state; :class:`~ast_toolkit.sim.core.LandingSim`
runs them on the state reached by every frame and records what fires as an event. The
documentation's model page (``docs/model.md``, section The oracles) lists them with their limits.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from ast_toolkit.contract import AIRCRAFT_COLUMNS
from ast_toolkit.scenario import OraclesConfig


class AircraftState(NamedTuple):
    """The true aircraft state at one instant: the episode's aircraft columns, in their order
    (:data:`~ast_toolkit.contract.AIRCRAFT_COLUMNS`). A tuple, so that a frame's row is
    ``(*state, ...)``; the simulator reads it by name."""

    t_s: float
    h_agl_ft: float
    ra_ft: float
    hdot_fps: float
    vc_kts: float
    theta_deg: float
    q_dps: float
    alpha_deg: float
    nz_g: float
    main_wow: float
    nose_wow: float
    dist_ft: float
    elevator_deg: float
    throttle: float


if AircraftState._fields != AIRCRAFT_COLUMNS:
    raise AssertionError("AircraftState's fields must be AIRCRAFT_COLUMNS, in that order")


def state_fault(s: AircraftState) -> str | None:
    """Why the simulation cannot stand for state ``s``: ``nonfinite_state``, ``divergence`` (height
    below -20 ft or pitch beyond 90 deg), or None."""
    # A NaN or an infinity anywhere makes the sum not finite; only then is each value looked at.
    if not math.isfinite(sum(s)) and not all(math.isfinite(v) for v in s):
        return "nonfinite_state"
    if s.h_agl_ft < -20.0 or abs(s.theta_deg) > 90.0:
        return "divergence"
    return None


def hard_landing(sink_fps: float, o: OraclesConfig) -> dict | None:
    """A main-gear contact at ``sink_fps`` (ft/s, down positive) above the hard-landing limit."""
    if sink_fps > o.hard_landing_fps:
        return {"sink_fps": sink_fps, "limit_fps": o.hard_landing_fps}
    return None


def tail_strike(s: AircraftState, o: OraclesConfig) -> dict | None:
    """Main gears on the ground with the pitch above the tail-strike attitude."""
    if s.main_wow > 0.5 and s.theta_deg > o.tail_strike_pitch_deg:
        return {"theta_deg": s.theta_deg, "limit_deg": o.tail_strike_pitch_deg}
    return None


def loss_of_control(s: AircraftState, o: OraclesConfig) -> dict | None:
    """Airborne with the pitch, the load factor or the angle of attack out of its envelope (the
    first of them out, in that order)."""
    if s.main_wow > 0.5:
        return None
    if not o.pitch_min_deg <= s.theta_deg <= o.pitch_max_deg:
        return {"theta_deg": s.theta_deg, "limits_deg": [o.pitch_min_deg, o.pitch_max_deg]}
    if not o.nz_min_g <= s.nz_g <= o.nz_max_g:
        return {"nz_g": s.nz_g, "limits_g": [o.nz_min_g, o.nz_max_g]}
    if s.alpha_deg > o.alpha_max_deg:
        return {"alpha_deg": s.alpha_deg, "limit_deg": o.alpha_max_deg}
    return None
