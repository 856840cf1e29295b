"""The built-in pitch law (one lane of the pitch-rate law, registered as the lane law ``pitch``) and
the COM/MON monitor.

Pure Python on the contract and the scenario (no simulator, no JSBSim): the simulator
(:mod:`ast_toolkit.sim.core`) runs it every frame, and the root-cause attribution
(:mod:`ast_toolkit.measures.attribution`) re-runs it offline on an episode's recorded samples, bit for bit.
It follows the lane-law contract (:mod:`ast_toolkit.lanelaw`) with all its capabilities: it exposes
its mode, integrator, flare bias, flare time and debounce counts, snapshots and restores its state,
and runs a forced mode sequence.

Each lane runs every frame on its *own samples* of the pilot's pitch-rate set-point and of the
sensors (COM at t, MON at t + dt). The law, in nose-up degrees of elevator order::

    e      = u - q                                     pitch-rate error, deg/s
    n      = kff * u + kp * e + I                      nose-up demand, deg
    order  = rate_limit(clip(-n + bias))               JSBSim sign: positive = nose down, deg
    I     += ki(mode) * e * frame_s                    unless the order is saturated the same way
                                                       (anti-windup), clipped to the integrator limits

The integrator carries the trim (it starts at minus the trim elevator). Modes follow the samples
the lane took: FLIGHT -> FLARE below ``flare_ra_ft`` radio altitude (back above
``flare_exit_ra_ft``), -> GROUND after ``ground_debounce_frames`` frames of weight on wheels, back to
FLARE after ``air_debounce_frames`` frames without. In FLARE a nose-down bias builds up over
``flare_bias_ramp_s`` and the integrator gain is ``ki_flare``; in GROUND the integrator and bias wash
out towards zero with time constant ``ground_washout_s``.

The flare bias is continuous through every mode change but FLARE -> FLIGHT (where it is reset to
zero). It is ``flare_bias_deg * min(1, flare_time / flare_bias_ramp_s)``, the flare time counting up
one frame per FLARE frame; in GROUND the flare time washes out together with the bias (it is set to
the time on the ramp that gives the washed-out bias), so a lane that re-enters FLARE after a bounce
resumes the ramp from the bias it has, rising by one frame's ramp step, instead of jumping back to
the bias it had at touchdown. Two lanes that sample a bounce at
different instants can disagree on GROUND for many frames, and their integrators then stay apart.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import ast_toolkit
from ast_toolkit.contract import Mode
from ast_toolkit.scenario import LaneParams, MonitorConfig

#: The state :meth:`Lane.snapshot` captures, attribute by attribute (the mode, the integrator and the
#: last order in deg, the flare bias in deg, the flare time in s, the frames with and without weight
#: on wheels).
STATE = ("mode", "integrator_deg", "order_deg", "bias_deg", "flare_time_s", "wow_frames", "air_frames")


class Lane:
    """One lane of the pitch law; call :meth:`step` once per frame with the lane's samples.

    Args:
        params: the lane's resolved parameters.
        frame_s: frame period, s.
    """

    __slots__ = (
        "p", "frame_s", "mode", "integrator_deg", "order_deg", "bias_deg", "flare_time_s",
        "wow_frames", "air_frames", "_washout", "_rate_step", "_ki", "_ki_flare", "forced",
    )

    def __init__(self, params: LaneParams, frame_s: float):
        self.p = params
        self.frame_s = frame_s
        self._washout = math.exp(-frame_s / params.ground_washout_s)
        self._rate_step = params.rate_limit_dps * frame_s
        self._ki = params.ki * frame_s
        self._ki_flare = params.ki_flare * frame_s
        self.forced: Mode | None = None
        self.reset(0.0)

    def reset(self, trim_order_deg: float) -> None:
        """Start in FLIGHT, holding the trim elevator ``trim_order_deg`` (deg, JSBSim sign), on the
        mode logic (a forced mode ends)."""
        self.forced = None
        self.mode = Mode.FLIGHT
        self.integrator_deg = -trim_order_deg
        self.order_deg = trim_order_deg
        self.bias_deg = 0.0
        self.flare_time_s = 0.0
        self.wow_frames = 0
        self.air_frames = 0

    def observe(self) -> dict[str, float]:
        """The exposed signals: ``mode``, ``integrator_deg``, ``bias_deg`` (the flare bias now),
        ``flare_time_s``, ``wow_frames`` and ``air_frames``."""
        return {"mode": float(self.mode), "integrator_deg": self.integrator_deg, "bias_deg": self.bias_deg,
                "flare_time_s": self.flare_time_s, "wow_frames": float(self.wow_frames),
                "air_frames": float(self.air_frames)}

    def snapshot(self) -> tuple:
        """The lane's state (:data:`STATE`), to :meth:`restore` later."""
        return tuple(getattr(self, n) for n in STATE)

    def restore(self, state: tuple) -> None:
        """Put back a state :meth:`snapshot` took."""
        for name, value in zip(STATE, state, strict=True):
            setattr(self, name, value)

    def force_mode(self, mode: int | None) -> None:
        """From the next frame on, run in ``mode`` instead of the mode logic (None: the mode logic),
        with the mode changes' own resets: the flare time at FLARE entry, the bias at FLARE exit.
        The debounce counts go on counting."""
        self.forced = None if mode is None else Mode(mode)

    def _update_mode(self, ra_ft: float, wow: bool) -> None:
        p = self.p
        if wow:
            self.wow_frames += 1
            self.air_frames = 0
        else:
            self.air_frames += 1
            self.wow_frames = 0
        mode = self.mode
        if self.forced is not None:
            new = self.forced
            if mode == Mode.FLIGHT and new == Mode.FLARE:
                self.flare_time_s = 0.0
            elif mode == Mode.FLARE and new == Mode.FLIGHT:
                self.bias_deg = 0.0
            self.mode = new
            return
        if mode == Mode.GROUND:
            if self.air_frames >= p.air_debounce_frames:
                self.mode = Mode.FLARE
        elif self.wow_frames >= p.ground_debounce_frames:
            self.mode = Mode.GROUND
        elif mode == Mode.FLIGHT:
            if ra_ft < p.flare_ra_ft:
                self.mode = Mode.FLARE
                self.flare_time_s = 0.0
        elif ra_ft > p.flare_exit_ra_ft:  # FLARE, climbing away
            self.mode = Mode.FLIGHT
            self.bias_deg = 0.0

    def step(self, u_dps: float, q_dps: float, ra_ft: float, strut_ft: float) -> float:
        """Advance one frame on this lane's samples and return its elevator order.

        Args:
            u_dps: sampled pitch-rate set-point, deg/s.
            q_dps: sampled pitch rate, deg/s.
            ra_ft: sampled radio altitude, ft.
            strut_ft: sampled main-strut compression, ft (weight on wheels above the threshold).

        Returns:
            The elevator order, deg (JSBSim sign: positive = trailing edge down).
        """
        p = self.p
        self._update_mode(ra_ft, strut_ft > p.wow_compression_ft)
        mode = self.mode
        e = u_dps - q_dps
        if mode == Mode.GROUND:
            self.integrator_deg *= self._washout
            self.bias_deg *= self._washout
            if p.flare_bias_deg != 0.0:  # the flare time that gives this bias on the ramp
                self.flare_time_s = p.flare_bias_ramp_s * self.bias_deg / p.flare_bias_deg
            ki = 0.0
        elif mode == Mode.FLARE:
            self.flare_time_s += self.frame_s
            self.bias_deg = p.flare_bias_deg * min(1.0, self.flare_time_s / p.flare_bias_ramp_s)
            ki = self._ki_flare
        else:
            ki = self._ki
        unsat = self.bias_deg - (p.kff * u_dps + p.kp * e + self.integrator_deg)
        if unsat < p.order_min_deg:
            order = p.order_min_deg
            windup = e > 0.0  # more nose-up demand would push further into the limit
        elif unsat > p.order_max_deg:
            order = p.order_max_deg
            windup = e < 0.0
        else:
            order = unsat
            windup = False
        if ki and not windup:
            i = self.integrator_deg + ki * e
            self.integrator_deg = min(max(i, p.integrator_min_deg), p.integrator_max_deg)
        prev = self.order_deg
        step = self._rate_step
        if order > prev + step:
            order = prev + step
        elif order < prev - step:
            order = prev - step
        self.order_deg = order
        return order


class PitchLaw:
    """The built-in law as a lane-law plug-in (entry point ``pitch``): its parameters are
    :class:`~ast_toolkit.scenario.LaneParams`, the keys of ``[fcc.lane]``."""

    version = ast_toolkit.__version__

    def validate(self, params: Mapping[str, Any]) -> dict[str, Any]:
        """The resolved parameters; raise ValueError naming a bad key."""
        from pydantic import ValidationError

        try:
            return LaneParams.model_validate(dict(params)).model_dump()
        except ValidationError as err:
            first = err.errors()[0]
            where = ".".join(str(x) for x in first["loc"]) or "(table)"
            raise ValueError(f"key {where!r}: {first['msg']}") from None

    def create(self, params: Mapping[str, Any], frame_s: float) -> Lane:
        return Lane(LaneParams.model_validate(dict(params)), frame_s)


#: The entry point's object.
PITCH_LAW = PitchLaw()


class Monitor:
    """Trips, latched, when d = |order_COM - order_MON| > threshold for N consecutive frames."""

    __slots__ = ("threshold_deg", "confirm_frames", "count", "tripped", "trip_frame")

    def __init__(self, config: MonitorConfig):
        self.threshold_deg = config.threshold_deg
        self.confirm_frames = config.confirm_frames
        self.reset()

    def reset(self) -> None:
        self.count = 0
        self.tripped = False
        self.trip_frame = -1

    def update(self, d_deg: float, frame: int) -> bool:
        """Feed one frame's discrepancy; True on the frame the monitor trips."""
        if d_deg > self.threshold_deg:
            self.count += 1
        else:
            self.count = 0
        if not self.tripped and self.count >= self.confirm_frames:
            self.tripped = True
            self.trip_frame = frame
            return True
        return False
