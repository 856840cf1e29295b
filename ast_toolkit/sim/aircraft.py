"""The JSBSim aircraft: one silent executive per simulator, trimmed on final approach.

JSBSim's own trim (``simulation/do_simple_trim``) fails for the shipped A320 in landing
configuration (flaps full, gear down): it reports "Trim Failed" at every approach speed tried. So
:func:`trim_approach` solves the longitudinal trim itself with :func:`scipy.optimize.root` over
angle of attack, elevator and throttle, for zero body-axis accelerations ``udot``, ``wdot`` and zero
pitch acceleration ``qdot`` on the requested glide path. Engines are brought to their steady state
for each throttle (``FGPropulsion.get_steady_state``), as JSBSim's trim does.

A trim is a function of the aircraft configuration and the trimmed condition alone: every solve runs
on an executive created for it. JSBSim keeps state across ``run_ic()``, so a solve on an executive
that has flown would make the trim, and so the episode, depend on what flew before it in the
process. Solutions are kept in a process-wide LRU cache of :data:`TRIM_CACHE_SIZE` conditions.
"""

from __future__ import annotations

import math
import os
from collections import OrderedDict
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from scipy.optimize import root

from ast_toolkit.scenario import AircraftConfig
from ast_toolkit.sim import properties as P
from ast_toolkit.sim.model import GROUND_SPOILER_CMD, model_root

# JSBSim reads this when the executive is created: level 0 silences its console banner and notes.
os.environ.setdefault("JSBSIM_DEBUG", "0")

import jsbsim  # noqa: E402  (must follow JSBSIM_DEBUG)

#: Accelerations below which a trim is accepted: ft/s^2 for udot and wdot, rad/s^2 for qdot.
TRIM_TOL_ACCEL_FPS2 = 1e-3
TRIM_TOL_QDOT_RAD_S2 = 1e-5

FLAPS_FULL_DEG = 40.0

#: Trimmed conditions kept per process (a dispersed campaign trims a new condition every episode).
TRIM_CACHE_SIZE = 256


class TrimError(RuntimeError):
    """The requested approach cannot be trimmed (for example, the elevator saturates)."""


@dataclass(frozen=True)
class Trim:
    """A trimmed approach state.

    Attributes:
        h_agl_ft: height above ground of the trimmed condition, ft.
        vc_kts: calibrated airspeed of the trimmed condition, kt.
        gamma_deg: flight-path angle of the trimmed condition, deg (negative = descent).
        alpha_deg: angle of attack, deg.
        theta_deg: pitch attitude, deg.
        elevator_deg: elevator deflection, deg (JSBSim sign: positive = trailing edge down).
        throttle: throttle command in [0, 1], both engines.
        residual: (3,) array: udot ft/s^2, wdot ft/s^2, qdot rad/s^2 at the trim point.
    """

    h_agl_ft: float
    vc_kts: float
    gamma_deg: float
    alpha_deg: float
    theta_deg: float
    elevator_deg: float
    throttle: float
    residual: tuple[float, float, float]


class _Surfaces(Protocol):
    def elevator_norm(self, elevator_deg: float) -> float: ...


class Aircraft:
    """A JSBSim executive holding the aircraft, re-created by :meth:`reset` for every episode.

    Each simulator owns its aircraft, and no two :class:`Aircraft` share an executive.

    Args:
        config: the scenario's ``[aircraft]`` section.
    """

    def __init__(self, config: AircraftConfig):
        self.config = config
        self.dt_s = 1.0 / config.integration_hz
        # The elevator channel maps cmd-norm [-1, 1] onto [min, max] deg asymmetrically; measured
        # from the model so no aircraft constant is copied here.
        self.elevator_min_deg, self.elevator_max_deg = elevator_range(config)
        self.fdm = _create(config)

    def deploy_ground_spoilers(self, fraction: float = 1.0) -> None:
        """Extend the ground spoilers to ``fraction`` of their travel (the automatic lift dump)."""
        self.fdm[GROUND_SPOILER_CMD] = fraction

    def elevator_norm(self, elevator_deg: float) -> float:
        """The ``fcs/elevator-cmd-norm`` that gives ``elevator_deg`` (clipped to the surface)."""
        if elevator_deg >= 0.0:
            return min(elevator_deg / self.elevator_max_deg, 1.0)
        return max(-elevator_deg / self.elevator_min_deg, -1.0)

    def trim(self, h_agl_ft: float, vc_kts: float, gamma_deg: float) -> Trim:
        """Trim the aircraft in straight flight on a glide path of ``gamma_deg`` (negative = descent).

        See :func:`trim_approach` (the arguments, in the same units): the solve does not touch this
        aircraft's executive.

        Raises:
            TrimError: no trim within the surface and throttle limits.
        """
        return trim_approach(self.config, h_agl_ft, vc_kts, gamma_deg)

    def reset(self, trim: Trim) -> None:
        """Put the aircraft in the trimmed state, ready for ``run()``.

        JSBSim keeps state across ``run_ic()`` (see ``tests/test_aircraft.py``), so a reused
        executive is re-created here: that costs a few ms and makes episode k in a worker
        bit-identical to the same episode in a fresh process.
        """
        self.fdm = _create(self.config)
        initialize(self.fdm, self, trim.h_agl_ft, trim.vc_kts, trim.gamma_deg, trim.alpha_deg,
                   trim.elevator_deg, trim.throttle)


# -- executives and initial conditions -----------------------------------------------------------

def _create(config: AircraftConfig) -> jsbsim.FGFDMExec:
    """A new silent executive with the aircraft loaded and fuelled."""
    fdm = jsbsim.FGFDMExec(str(model_root(config.model)))
    fdm.set_debug_level(0)
    fdm.disable_output()  # never writes a file
    if not fdm.load_model(config.model):
        raise RuntimeError(f"JSBSim could not load aircraft {config.model!r}")
    fdm.set_dt(1.0 / config.integration_hz)
    for i in range(2):
        fdm[f"propulsion/tank[{i}]/contents-lbs"] = config.fuel_per_tank_lbs
    return fdm


_RANGES: dict[AircraftConfig, tuple[float, float]] = {}


def elevator_range(config: AircraftConfig) -> tuple[float, float]:
    """(min, max) elevator deflection, deg, at cmd-norm -1 and +1, measured once per configuration."""
    if config not in _RANGES:
        fdm = _create(config)
        out = []
        for norm in (-1.0, 1.0):
            fdm[P.FCS_ELEVATOR_CMD_NORM] = norm
            fdm.run_ic()
            out.append(fdm[P.FCS_ELEVATOR_POS_DEG])
        _RANGES[config] = (out[0], out[1])
    return _RANGES[config]


def initialize(fdm: jsbsim.FGFDMExec, surfaces: _Surfaces, h_agl_ft: float, vc_kts: float, gamma_deg: float,
               alpha_deg: float, elevator_deg: float, throttle: float) -> None:
    """Put ``fdm`` in straight flight at the given approach state, controls set, engines steady.

    Args:
        fdm: the executive.
        surfaces: maps an elevator deflection (deg) to its cmd-norm (an :class:`Aircraft`).
        h_agl_ft: height above ground, ft.
        vc_kts: calibrated airspeed, kt.
        gamma_deg: flight-path angle, deg (negative = descent).
        alpha_deg: angle of attack, deg.
        elevator_deg: elevator deflection, deg (JSBSim sign).
        throttle: both engines' throttle, in [0, 1].
    """
    fdm[P.IC_TERRAIN_FT] = 0.0
    fdm[P.IC_LAT_DEG] = 43.6
    fdm[P.IC_LON_DEG] = 1.37
    fdm[P.IC_PSI_DEG] = 0.0
    fdm[P.IC_H_AGL_FT] = h_agl_ft
    fdm[P.IC_VC_KTS] = vc_kts
    fdm[P.IC_GAMMA_DEG] = gamma_deg
    fdm[P.IC_ALPHA_DEG] = alpha_deg
    fdm[P.IC_BETA_DEG] = 0.0
    fdm[P.IC_PHI_DEG] = 0.0
    fdm[P.IC_P_RAD_SEC] = 0.0
    fdm[P.IC_Q_RAD_SEC] = 0.0
    fdm[P.IC_R_RAD_SEC] = 0.0
    fdm[P.FCS_FLAP_CMD_NORM] = 1.0
    fdm[P.GEAR_CMD_NORM] = 1.0
    fdm[P.FCS_PITCH_TRIM_CMD_NORM] = 0.0
    fdm[P.FCS_AILERON_CMD_NORM] = 0.0
    fdm[P.FCS_RUDDER_CMD_NORM] = 0.0
    fdm[GROUND_SPOILER_CMD] = 0.0
    fdm[P.FCS_ELEVATOR_CMD_NORM] = surfaces.elevator_norm(elevator_deg)
    for i in range(2):
        fdm[P.FCS_THROTTLE_CMD_NORM.format(i=i)] = throttle
    fdm[P.PROP_SET_RUNNING] = -1
    fdm.run_ic()
    # Surfaces with kinematic actuators start at their commanded position, not travelling.
    fdm[P.FCS_FLAP_POS_DEG] = FLAPS_FULL_DEG
    fdm[P.GEAR_POS_NORM] = 1.0
    fdm.get_propulsion().get_steady_state()
    # One pass of every model with integration held: derivatives of this exact state.
    fdm.suspend_integration()
    fdm.run()
    fdm.resume_integration()


def _accelerations(fdm: jsbsim.FGFDMExec) -> np.ndarray:
    return np.array([fdm[P.UDOT_FPS2], fdm[P.WDOT_FPS2], fdm[P.QDOT_RAD_SEC2]])


# -- trim ------------------------------------------------------------------------------------------

_TRIMS: OrderedDict[tuple[AircraftConfig, float, float, float], Trim] = OrderedDict()


def trim_cache_size() -> int:
    """Number of trims cached in this process (at most :data:`TRIM_CACHE_SIZE`)."""
    return len(_TRIMS)


def trim_approach(config: AircraftConfig, h_agl_ft: float, vc_kts: float, gamma_deg: float) -> Trim:
    """Trim ``config`` in straight flight on a glide path, solved on a freshly created executive.

    The result depends on these arguments alone; it is cached (LRU, :data:`TRIM_CACHE_SIZE`
    conditions per process; a solve costs tens of ms). Failures are not cached.

    Args:
        config: the scenario's ``[aircraft]`` section.
        h_agl_ft: height above ground, ft.
        vc_kts: calibrated airspeed, kt.
        gamma_deg: flight-path angle, deg (negative = descent).

    Raises:
        TrimError: no trim within the surface and throttle limits.
    """
    key = (config, float(h_agl_ft), float(vc_kts), float(gamma_deg))
    hit = _TRIMS.get(key)
    if hit is not None:
        _TRIMS.move_to_end(key)
        return hit
    _, h_agl_ft, vc_kts, gamma_deg = key
    aircraft = Aircraft(config)  # a fresh executive, for this solve only
    fdm = aircraft.fdm

    def residual(x: np.ndarray) -> np.ndarray:
        alpha_deg, elevator_deg, throttle = x
        initialize(fdm, aircraft, h_agl_ft, vc_kts, gamma_deg, alpha_deg, elevator_deg, throttle)
        a = _accelerations(fdm)
        # qdot scaled to weigh like the translational accelerations (1 deg/s^2 ~ 1 ft/s^2).
        return np.array([a[0], a[1], math.degrees(a[2])])

    sol = root(residual, x0=np.array([5.0, -15.0, 0.3]), method="hybr", options={"xtol": 1e-12})
    alpha_deg, elevator_deg, throttle = (float(v) for v in sol.x)
    initialize(fdm, aircraft, h_agl_ft, vc_kts, gamma_deg, alpha_deg, elevator_deg, throttle)
    acc = _accelerations(fdm)
    # Accepted on the residuals, not on ``sol.success``: hybr reports "not making progress" at some
    # conditions where it has converged to 1e-13 (its xtol of 1e-12 is stricter than needed).
    ok = (
        aircraft.elevator_min_deg < elevator_deg < aircraft.elevator_max_deg
        and 0.0 <= throttle <= 1.0
        and abs(acc[0]) < TRIM_TOL_ACCEL_FPS2
        and abs(acc[1]) < TRIM_TOL_ACCEL_FPS2
        and abs(acc[2]) < TRIM_TOL_QDOT_RAD_S2
    )
    if not ok:
        raise TrimError(
            f"cannot trim {config.model} at {h_agl_ft:g} ft AGL, {vc_kts:g} kt, glide path {-gamma_deg:g} deg, "
            f"{config.fuel_per_tank_lbs:g} lb of fuel per tank (solution: alpha {alpha_deg:.2f} deg, elevator "
            f"{elevator_deg:.2f} deg, throttle {throttle:.3f}; residual udot {acc[0]:.2e} ft/s^2, "
            f"wdot {acc[1]:.2e} ft/s^2, qdot {acc[2]:.2e} rad/s^2)"
        )
    result = Trim(
        h_agl_ft=h_agl_ft,
        vc_kts=vc_kts,
        gamma_deg=gamma_deg,
        alpha_deg=alpha_deg,
        theta_deg=alpha_deg + gamma_deg,
        elevator_deg=elevator_deg,
        throttle=throttle,
        residual=(float(acc[0]), float(acc[1]), float(acc[2])),
    )
    _TRIMS[key] = result
    while len(_TRIMS) > TRIM_CACHE_SIZE:
        _TRIMS.popitem(last=False)
    return result
