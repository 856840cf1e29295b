"""An example lane law for ast_toolkit: a proportional-integral pitch-rate law without modes.

It follows the lane-law contract (``ast_toolkit.lanelaw``): ``reset``, ``step`` and ``observe``, and
the optional ``snapshot``/``restore``. It has no flare or ground mode, so it does not expose
``mode`` and cannot run a forced mode sequence; the attribution says so and evaluates the rest.

The law, in nose-up degrees of elevator order (JSBSim sign: positive = nose down)::

    e      = u - q
    order  = clip(-(kff * u + kp * e + I), order_min_deg, order_max_deg)
    I     += ki * e * frame_s          unless the order is saturated the same way
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

DEFAULTS = {"kff": 0.8, "kp": 1.5, "ki": 1.5, "order_min_deg": -25.0, "order_max_deg": 25.0}


class PiLane:
    """One lane of the law."""

    def __init__(self, params: Mapping[str, float], frame_s: float):
        self.p = dict(params)
        self.ki_dt = self.p["ki"] * frame_s
        self.integrator_deg = 0.0

    def reset(self, trim_order_deg: float) -> None:
        self.integrator_deg = -trim_order_deg

    def step(self, u_dps: float, q_dps: float, ra_ft: float, strut_ft: float) -> float:
        p = self.p
        e = u_dps - q_dps
        order = -(p["kff"] * u_dps + p["kp"] * e + self.integrator_deg)
        if order < p["order_min_deg"]:
            order, windup = p["order_min_deg"], e > 0.0
        elif order > p["order_max_deg"]:
            order, windup = p["order_max_deg"], e < 0.0
        else:
            windup = False
        if not windup:
            self.integrator_deg += self.ki_dt * e
        return order

    def observe(self) -> dict[str, float]:
        return {"integrator_deg": self.integrator_deg}

    def snapshot(self) -> float:
        return self.integrator_deg

    def restore(self, state: float) -> None:
        self.integrator_deg = state


class PiLaw:
    """The plug-in: validates its parameter table and creates lanes."""

    version = "1.0.0"

    def validate(self, params: Mapping[str, Any]) -> dict[str, float]:
        unknown = sorted(set(params) - set(DEFAULTS))
        if unknown:
            raise ValueError(f"key {unknown[0]!r} is not a parameter of pi_pitch (parameters: {', '.join(DEFAULTS)})")
        out = {**DEFAULTS, **params}
        for key, value in out.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"key {key!r}: value {value!r} is not a number")
            out[key] = float(value)
        if not out["order_min_deg"] < 0.0 < out["order_max_deg"]:
            raise ValueError("order_min_deg < 0 < order_max_deg is required")
        return out

    def create(self, params: Mapping[str, Any], frame_s: float) -> PiLane:
        return PiLane(params, frame_s)


LAW = PiLaw()
