"""The flight-control computer's models: the lanes' pitch-rate law, its per-lane overrides, and
the keys that give a lane a law of its own (a registered plug-in or an FMU).

:class:`LaneOverride` is built from :class:`LaneParams`, so the two can never disagree on keys,
units or ranges; :meth:`FccConfig.lane_params` resolves one lane.
"""

from __future__ import annotations

import copy
from typing import Any, Literal

from pydantic import ValidationError, create_model, model_validator
from pydantic.fields import FieldInfo

from ast_toolkit.scenario.errors import cross_key
from ast_toolkit.scenario.fields import SLUG_PATTERN
from ast_toolkit.scenario.fields import declared as _field
from ast_toolkit.scenario.section import Section, control_free


class LaneParams(Section):
    """One lane of the pitch-rate law, used by both COM and MON unless overridden below.
    Elevator orders are in degrees, JSBSim sign (positive = trailing edge down = nose down)."""

    kff: float = _field(0.8, "Feed-forward gain on the pitch-rate set-point, deg/(deg/s).", ge=0.0, le=10.0)
    kp: float = _field(1.5, "Proportional gain on pitch-rate error, deg/(deg/s).", ge=0.0, le=10.0)
    ki: float = _field(1.5, "Integral gain on pitch-rate error, deg/deg.", ge=0.0, le=10.0)
    ki_flare: float = _field(0.4, "Integral gain in FLARE mode, deg/deg.", ge=0.0, le=10.0)
    integrator_min_deg: float = _field(-25.0, "Integrator lower limit, deg of nose-up order.", ge=-40.0, le=0.0)
    integrator_max_deg: float = _field(30.0, "Integrator upper limit, deg of nose-up order.", ge=0.0, le=40.0)
    order_min_deg: float = _field(-25.0, "Elevator order lower limit (nose up), deg.", ge=-30.0, le=0.0)
    order_max_deg: float = _field(25.0, "Elevator order upper limit (nose down), deg.", ge=0.0, le=35.0)
    rate_limit_dps: float = _field(2000.0, "Elevator order rate limit, deg/s.", gt=0.0, le=10000.0)
    flare_ra_ft: float = _field(50.0, "FLIGHT to FLARE below this radio altitude, ft.", ge=0.0, le=200.0)
    flare_exit_ra_ft: float = _field(100.0, "FLARE back to FLIGHT above this radio altitude, ft.", ge=0.0, le=400.0,
                                     note="And >= flare_ra_ft.")
    flare_bias_deg: float = _field(2.0, "Nose-down order added progressively in FLARE, deg.", ge=0.0, le=10.0)
    flare_bias_ramp_s: float = _field(8.0, "Time to reach the full flare bias, s.", gt=0.0, le=30.0)
    wow_compression_ft: float = _field(0.01, "Main-strut compression read as weight on wheels, ft.", ge=0.0, le=1.0)
    ground_debounce_frames: int = _field(
        50, "Frames of weight on wheels to enter GROUND.", ge=1, le=500,
        note="A ground contact about this long (a bounce) can be counted to the end by one lane and not by the other.")
    air_debounce_frames: int = _field(10, "Frames without weight on wheels to leave GROUND.", ge=1, le=500)
    ground_washout_s: float = _field(
        0.2, "Time constant of the integrator and bias washout in GROUND (the ground law is close to a "
        "direct law), s.", gt=0.0, le=30.0)

    @model_validator(mode="after")
    def _ordered(self) -> LaneParams:
        if self.flare_exit_ra_ft < self.flare_ra_ft:
            raise cross_key("{1} must be >= {0}", ("flare_ra_ft", self.flare_ra_ft),
                            ("flare_exit_ra_ft", self.flare_exit_ra_ft))
        return self


def _optional_copy(field: FieldInfo) -> tuple[Any, FieldInfo]:
    optional = copy.copy(field)
    optional.default = None
    optional.default_factory = None
    return (field.annotation | None, optional)


#: A lane-law parameter or FMU start value: a number, a boolean or a string.
LawValue = bool | int | float | str

#: The keys of ``[fcc.com]`` and ``[fcc.mon]`` that choose the lane's law, besides the built-in law's.
LAW_KEYS = ("law", "params", "fmu", "fmu_sha256", "variables", "start")


class _LawChoice(Section):
    """The keys that choose a lane's law (the rest of the table are the built-in law's overrides)."""

    law: str | None = _field(
        None, "The lane's law: the name of a lane law registered in the entry-point group "
        "ast_toolkit.lane_laws (the built-in law is \"pitch\"). Left out: the built-in law, or the FMU below.",
        example="mylaw", max_length=100, pattern=SLUG_PATTERN)
    params: dict[str, LawValue] | None = _field(
        None, "The registered law's own parameter table, validated by the law (not for the built-in law, "
        "whose parameters are the keys of [fcc.lane] and this table's overrides).", example={"gain": 1.2})
    fmu: str | None = _field(
        None, "An FMU (FMI 2.0 or 3.0 co-simulation) running the lane's law: its path, relative to the "
        "scenario file.", example="laws/mon.fmu", min_length=1, max_length=4096)
    fmu_sha256: str | None = _field(
        None, "The FMU file's SHA-256 (64 hex digits). Left out: taken from the file when the scenario is "
        "loaded; given: the file must have it.", pattern=r"^[0-9a-f]{64}$", shape="64 lower-case hex digits")
    variables: dict[str, str] | None = _field(
        None, "The FMU's variable for each of the toolkit's signals (u_dps, q_dps, ra_ft, strut_ft, order_deg, "
        "trim_order_deg, mode, integrator_deg, force_mode); left out: the FMU uses the toolkit's names.",
        example={"q_dps": "pitch_rate"})
    start: dict[str, LawValue] | None = _field(
        None, "Start values of the FMU's parameters, by the FMU's names.", example={"kp": 1.5})

    @model_validator(mode="after")
    def _one_law(self) -> _LawChoice:
        if self.law is not None and self.fmu is not None:
            raise cross_key("{0} and {1}: a lane runs one law, name either", ("law", self.law), ("fmu", self.fmu))
        if self.params is not None and (self.law is None or self.law == "pitch"):
            raise cross_key("{0} is the parameter table of a registered law other than the built-in one: "
                            "set {1} (the built-in law's parameters are the keys of [fcc.lane])",
                            ("params", self.params), ("law", self.law))
        for key in ("fmu_sha256", "variables", "start"):
            if getattr(self, key) is not None and self.fmu is None:
                raise cross_key("{0} needs {1}", (key, getattr(self, key)), ("fmu", self.fmu))
        for key in ("params", "variables", "start"):
            for name in getattr(self, key) or {}:
                control_free(name)
        return self

    @property
    def builtin(self) -> bool:
        """Whether the lane runs the built-in law."""
        return self.fmu is None and self.law in (None, "pitch")


#: Per-lane overrides: any key of ``[fcc.lane]``, for one lane only (dissimilar lanes), and the keys
#: that choose another law for the lane. It is built from :class:`LaneParams` so the two can never
#: disagree on keys, units or ranges.
LaneOverride = create_model(
    "LaneOverride",
    __base__=_LawChoice,
    **{k: _optional_copy(f) for k, f in LaneParams.model_fields.items()},
)


class FccConfig(Section):
    """The flight-control computer: lane frame, COM/MON skew, and the lanes' pitch-rate law."""

    frame_s: float = _field(0.01, "Lane frame period, s.", ge=0.005, le=0.05,
                            note="And aircraft.integration_hz * frame_s must be a whole number.")
    max_delay_s: float = _field(
        0.005, "Largest MON sampling delay after COM, s (delay action -1 maps to 0, +1 to this value).",
        ge=0.0, le=0.05, note="And at most frame_s.")
    lane: LaneParams = _field(LaneParams, "")
    com: LaneOverride = _field(  # type: ignore[valid-type]
        LaneOverride,
        "Per-lane overrides, for dissimilar lanes: any key of [fcc.lane], with the same unit and range, "
        "applied to that lane only on top of [fcc.lane]. Empty by default: both lanes run the same law. "
        "The merged lane is validated as a whole (e.g. flare_exit_ra_ft >= flare_ra_ft). Or the lane "
        "runs a law of your own: law = \"<a registered lane law>\" with its params table, or fmu = "
        "\"<path>.fmu\" with its variables and start tables (the documentation's Lane laws page).",
        example={"kp": 1.6})
    mon: LaneOverride = _field(  # type: ignore[valid-type]
        LaneOverride, "The MON lane's overrides, as [fcc.com] for COM.",
        example={"kp": 1.6, "ground_debounce_frames": 12})

    @model_validator(mode="after")
    def _delay_within_frame(self) -> FccConfig:
        if self.max_delay_s > self.frame_s + 1e-12:
            raise cross_key("{0} must be <= {1}", ("max_delay_s", self.max_delay_s), ("frame_s", self.frame_s))
        for name in ("com", "mon"):
            table = getattr(self, name)
            if not table.builtin:
                overrides = sorted(k for k in LaneParams.model_fields if getattr(table, k) is not None)
                if overrides:
                    which = f"law {table.law!r}" if table.law is not None else f"fmu {table.fmu!r}"
                    raise cross_key("{0} is a key of the built-in law; a lane that runs {1} takes its parameters "
                                    f"from [fcc.{name}.{'params' if table.law is not None else 'start'}]",
                                    (f"{name}.{overrides[0]}", getattr(table, overrides[0])),
                                    (f"{name}.{'law' if table.law is not None else 'fmu'}", which))
            try:
                self.lane_params(name)  # validates the merged lane
            except ValidationError as err:
                first = err.errors()[0]
                ctx = first.get("ctx", {})
                if first["type"] != "cross_key":
                    raise
                raise cross_key(ctx["rule"], *((f"{name}.{k}", v) for k, v in ctx["keys"])) from None
        return self

    def lane_params(self, lane: Literal["com", "mon"]) -> LaneParams:
        """The resolved parameters of one lane: ``[fcc.lane]`` with that lane's overrides."""
        override = getattr(self, lane).model_dump(exclude_none=True, exclude=set(LAW_KEYS))
        return LaneParams.model_validate({**self.lane.model_dump(), **override})
