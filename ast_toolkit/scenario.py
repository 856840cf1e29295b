"""Scenario files: TOML in, a validated and frozen :class:`Scenario` out.

A scenario is data. It is parsed with :mod:`tomllib` and validated by pydantic models that forbid
unknown keys, check types and ranges, and know the aircraft this toolkit has calibrated. Nothing in
a scenario file is ever evaluated as code. A bad file raises :class:`ScenarioError`, one message that
names the file, the key, the bad value and what is allowed; the CLI turns it into exit code 2.

Every key, its unit and its default is documented on the field below (``description=``) and in
``scenarios/a320_landing.toml``.
"""

from __future__ import annotations

import copy
import json
import tomllib
from pathlib import Path
from typing import Any, Literal

import tomli_w
from pydantic import BaseModel, ConfigDict, Field, ValidationError, create_model, model_validator
from pydantic.fields import FieldInfo

#: Aircraft whose approach configuration, trim and calibration this toolkit knows.
KNOWN_AIRCRAFT = ("A320",)


class ScenarioError(ValueError):
    """A scenario file that cannot be used; the message says where and why."""


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class AircraftConfig(_Section):
    """The aircraft, its configuration and the approach it starts on."""

    model: Literal["A320"] = Field("A320", description="JSBSim aircraft model name")
    h_agl_ft: float = Field(1000.0, ge=200.0, le=3000.0, description="start height above ground, ft")
    vc_kts: float = Field(155.0, ge=130.0, le=180.0, description="approach calibrated airspeed, kt")
    glide_path_deg: float = Field(3.0, ge=2.0, le=4.5, description="glide-path angle, deg")
    fuel_per_tank_lbs: float = Field(
        2000.0, ge=1000.0, le=20000.0, description="fuel in each of the two wing tanks, lb"
    )
    integration_hz: int = Field(
        1000, ge=200, le=4000, description="JSBSim integration rate, Hz (a multiple of the frame rate)"
    )
    ground_spoiler_delay_s: float = Field(
        0.6, ge=0.0, le=5.0,
        description="main gears on the ground this long, without a break, before the ground spoilers extend, s",
    )
    ground_spoiler_contact_fraction: float = Field(
        0.1, ge=0.0, le=1.0,
        description="share of the ground-spoiler travel extended at the first main-gear contact",
    )


class DispersionConfig(_Section):
    """Per-episode random perturbation of the initial approach state, drawn from the seed."""

    h_sd_ft: float = Field(0.0, ge=0.0, le=100.0, description="std of the start height, ft")
    vc_sd_kts: float = Field(0.0, ge=0.0, le=5.0, description="std of the start airspeed, kt")


class OperatorConfig(_Section):
    """The nominal pilot / autopilot: glide path, flare, touchdown, derotation."""

    glide_gain_fps_per_ft: float = Field(0.1, ge=0.0, le=1.0, description="glide-path height error to vertical-speed target, (ft/s)/ft")
    hdot_gain: float = Field(0.8, ge=0.0, le=5.0, description="vertical-speed error to pitch target, deg/(ft/s)")
    hdot_int_gain: float = Field(0.06, ge=0.0, le=2.0, description="integral of vertical-speed error to pitch target, deg/ft")
    pitch_gain_per_s: float = Field(1.5, ge=0.0, le=5.0, description="pitch error to pitch-rate command, (deg/s)/deg")
    max_pitch_rate_dps: float = Field(3.0, gt=0.0, le=10.0, description="operator pitch-rate command limit, deg/s")
    flare_ra_ft: float = Field(50.0, ge=10.0, le=150.0, description="radio altitude where the flare starts, ft")
    flare_tau_s: float = Field(3.0, gt=0.0, le=20.0, description="flare exponential time constant, s")
    flare_lead_s: float = Field(0.5, ge=0.0, le=5.0, description="the flare law acts on the radio altitude predicted this far ahead, s")
    touchdown_sink_fps: float = Field(1.5, ge=0.0, le=8.0, description="sink rate aimed for at touchdown, ft/s")
    retard_ra_ft: float = Field(20.0, ge=0.0, le=100.0, description="radio altitude where thrust goes to idle, ft")
    derotation_rate_dps: float = Field(2.0, gt=0.0, le=5.0, description="nose-lowering rate after main-gear touchdown, deg/s")
    speed_gain: float = Field(0.05, ge=0.0, le=1.0, description="autothrust proportional gain, 1/kt")
    speed_int_gain: float = Field(0.01, ge=0.0, le=1.0, description="autothrust integral gain, 1/(kt s)")


class LaneParams(_Section):
    """One lane of the pitch-rate law (both lanes unless overridden in ``[fcc.com]``/``[fcc.mon]``).

    Elevator orders are in degrees, JSBSim sign (positive = trailing edge down = nose down).
    """

    kff: float = Field(0.8, ge=0.0, le=10.0, description="feed-forward gain on the pitch-rate set-point, deg/(deg/s)")
    kp: float = Field(1.5, ge=0.0, le=10.0, description="proportional gain on pitch-rate error, deg/(deg/s)")
    ki: float = Field(1.5, ge=0.0, le=10.0, description="integral gain on pitch-rate error, deg/deg")
    ki_flare: float = Field(0.4, ge=0.0, le=10.0, description="integral gain in FLARE mode, deg/deg")
    integrator_min_deg: float = Field(-25.0, ge=-40.0, le=0.0, description="integrator lower limit, deg of nose-up order")
    integrator_max_deg: float = Field(30.0, ge=0.0, le=40.0, description="integrator upper limit, deg of nose-up order")
    order_min_deg: float = Field(-25.0, ge=-30.0, le=0.0, description="elevator order lower limit (nose up), deg")
    order_max_deg: float = Field(25.0, ge=0.0, le=35.0, description="elevator order upper limit (nose down), deg")
    rate_limit_dps: float = Field(2000.0, gt=0.0, le=10000.0, description="elevator order rate limit, deg/s")
    flare_ra_ft: float = Field(50.0, ge=0.0, le=200.0, description="FLIGHT to FLARE below this radio altitude, ft")
    flare_exit_ra_ft: float = Field(100.0, ge=0.0, le=400.0, description="FLARE back to FLIGHT above this radio altitude, ft")
    flare_bias_deg: float = Field(2.0, ge=0.0, le=10.0, description="nose-down order added progressively in FLARE, deg")
    flare_bias_ramp_s: float = Field(8.0, gt=0.0, le=30.0, description="time to reach the full flare bias, s")
    wow_compression_ft: float = Field(0.01, ge=0.0, le=1.0, description="main-strut compression read as weight on wheels, ft")
    ground_debounce_frames: int = Field(50, ge=1, le=500, description="frames of weight on wheels to enter GROUND")
    air_debounce_frames: int = Field(10, ge=1, le=500, description="frames without weight on wheels to leave GROUND")
    ground_washout_s: float = Field(0.2, gt=0.0, le=30.0, description="time constant of the integrator and bias washout in GROUND, s")

    @model_validator(mode="after")
    def _ordered(self) -> LaneParams:
        if self.flare_exit_ra_ft < self.flare_ra_ft:
            raise ValueError(
                f"flare_exit_ra_ft ({self.flare_exit_ra_ft}) must be >= flare_ra_ft ({self.flare_ra_ft})"
            )
        return self


def _optional_copy(field: FieldInfo) -> tuple[Any, FieldInfo]:
    optional = copy.copy(field)
    optional.default = None
    optional.default_factory = None
    return (field.annotation | None, optional)


#: Per-lane overrides: any key of ``[fcc.lane]``, for one lane only (dissimilar lanes). It is built
#: from :class:`LaneParams` so the two can never disagree on keys, units or ranges.
LaneOverride = create_model(
    "LaneOverride",
    __base__=_Section,
    **{k: _optional_copy(f) for k, f in LaneParams.model_fields.items()},
)


class FccConfig(_Section):
    """The flight-control computer: frame, COM/MON skew, and the lanes' law."""

    frame_s: float = Field(0.01, ge=0.005, le=0.05, description="lane frame period, s")
    max_delay_s: float = Field(0.005, ge=0.0, le=0.05, description="largest MON sampling delay after COM, s (action 1 maps onto [0, max])")
    lane: LaneParams = Field(default_factory=LaneParams)
    com: LaneOverride = Field(default_factory=LaneOverride)  # type: ignore[valid-type]
    mon: LaneOverride = Field(default_factory=LaneOverride)  # type: ignore[valid-type]

    @model_validator(mode="after")
    def _delay_within_frame(self) -> FccConfig:
        if self.max_delay_s > self.frame_s + 1e-12:
            raise ValueError(f"max_delay_s ({self.max_delay_s}) must be <= frame_s ({self.frame_s})")
        for name in ("com", "mon"):
            self.lane_params(name)  # validates the merged lane
        return self

    def lane_params(self, lane: Literal["com", "mon"]) -> LaneParams:
        """The resolved parameters of one lane: ``[fcc.lane]`` with that lane's overrides."""
        override = getattr(self, lane).model_dump(exclude_none=True)
        return LaneParams.model_validate({**self.lane.model_dump(), **override})


class MonitorConfig(_Section):
    """The COM/MON comparison monitor."""

    threshold_deg: float = Field(4.0, gt=0.0, le=30.0, description="discrepancy threshold on |dq_COM - dq_MON|, deg")
    confirm_frames: int = Field(5, ge=1, le=1000, description="consecutive frames above threshold to trip")
    on_trip: Literal["stop", "continue"] = Field("stop", description="after a (latched) trip: end the episode, or fly on with COM alone")


class OraclesConfig(_Section):
    """Limits of the failure oracles."""

    hard_landing_fps: float = Field(10.0, gt=0.0, le=30.0, description="sink rate at main-gear touchdown above which a landing is hard, ft/s")
    tail_strike_pitch_deg: float = Field(11.5, gt=0.0, le=20.0, description="pitch attitude on the ground above which the tail strikes, deg")
    pitch_min_deg: float = Field(-20.0, ge=-90.0, le=0.0, description="loss of control below this pitch attitude, deg")
    pitch_max_deg: float = Field(30.0, ge=0.0, le=90.0, description="loss of control above this pitch attitude, deg")
    nz_min_g: float = Field(-1.0, ge=-5.0, le=1.0, description="loss of control below this load factor, g")
    nz_max_g: float = Field(2.5, ge=1.0, le=6.0, description="loss of control above this load factor, g")
    alpha_max_deg: float = Field(16.0, gt=0.0, le=30.0, description="loss of control (stall) above this angle of attack, deg")
    bounce_min_airborne_s: float = Field(0.05, ge=0.0, le=2.0, description="main gears off the ground this long after touchdown count as a bounce, s")


class AdversaryConfig(_Section):
    """How the adversary's action enters the system."""

    u_max_dps: float = Field(3.0, gt=0.0, le=20.0, description="pitch-rate set-point for action u = 1, deg/s")
    mode: Literal["add", "replace"] = Field("add", description="u is added to the operator's set-point, or replaces it")


class EpisodeConfig(_Section):
    """When an episode ends."""

    max_time_s: float = Field(90.0, gt=0.0, le=600.0, description="hard limit on simulated time, s")
    rollout_s: float = Field(5.0, ge=0.0, le=60.0, description="ground roll after main-gear touchdown before the episode ends, s")


class CampaignConfig(_Section):
    """A search campaign: which attacker, over which policies, for how long (``ast-toolkit run``)."""

    agent: str = Field("cmaes", min_length=1, max_length=50, description="attacker name (see `ast-toolkit agents`)")
    policy: Literal["mlp", "linear", "fourier", "tone"] | None = Field(
        None, description="candidate parameterisation; None = the attacker's own default"
    )
    hidden: int = Field(16, ge=1, le=256,
                        description="hidden units of the mlp policy, and of each of the two layers of the SAC actor")
    harmonics: int = Field(4, ge=1, le=32, description="frequencies of the fourier policy")
    episodes: int = Field(400, ge=0, le=10_000_000, description="budget in episodes (0 = no limit)")
    sim_seconds: float = Field(0.0, ge=0.0, description="budget in simulated seconds (0 = no limit)")
    objective: Literal["sustained_d", "return", "max_d", "trip"] = Field(
        "sustained_d", description="the fitness attackers maximise (see ast_toolkit.campaign.OBJECTIVES)"
    )
    seed: int = Field(0, ge=0, le=2**31 - 1, description="campaign seed: the attacker's and every episode's")
    workers: int = Field(0, ge=0, le=512, description="rollout worker processes (0 = one per core)")
    backend: Literal["process", "serial", "ray"] = Field(
        "process", description="where rollouts fly: worker processes, this process, or Ray actors"
    )
    address: str | None = Field(
        None, pattern=r"^(auto|\[[0-9A-Fa-f:.]+\]:\d{1,5}|[A-Za-z0-9._-]+:\d{1,5})$",
        description="the Ray cluster to join, HOST:PORT or auto (backend ray); None = a local Ray instance",
    )
    traces_per_generation: int = Field(
        1, ge=0, le=1000, description="best episodes of each generation saved as traces"
    )
    trace_records_only: bool = Field(
        True, description="save a generation's best only when it beats every earlier episode (a new record)"
    )
    failure_traces: Literal["distinct", "all"] = Field(
        "distinct", description="save every failing episode, or only the first of each kind"
    )
    max_failure_traces: int = Field(
        50, ge=0, le=100_000, description="failing episodes saved as traces, at most (the first ones)"
    )
    max_record_traces: int = Field(
        100, ge=0, le=100_000,
        description="record traces (each generation's best, and each candidate group's best) saved, at most "
        "(the first ones; a count of files, 0 to 100000)",
    )
    params: dict[str, Any] = Field(
        default_factory=dict, description="the attacker's hyper-parameters, checked by the attacker"
    )


class Scenario(_Section):
    """A whole scenario file, validated and frozen."""

    name: str = Field("scenario", min_length=1, max_length=100, description="a short name for reports")
    description: str = Field("", max_length=2000)
    aircraft: AircraftConfig = Field(default_factory=AircraftConfig)
    dispersion: DispersionConfig = Field(default_factory=DispersionConfig)
    operator: OperatorConfig = Field(default_factory=OperatorConfig)
    fcc: FccConfig = Field(default_factory=FccConfig)
    monitor: MonitorConfig = Field(default_factory=MonitorConfig)
    oracles: OraclesConfig = Field(default_factory=OraclesConfig)
    adversary: AdversaryConfig = Field(default_factory=AdversaryConfig)
    episode: EpisodeConfig = Field(default_factory=EpisodeConfig)
    campaign: CampaignConfig = Field(default_factory=CampaignConfig)

    @model_validator(mode="after")
    def _substeps_integer(self) -> Scenario:
        steps = self.aircraft.integration_hz * self.fcc.frame_s
        if abs(steps - round(steps)) > 1e-9:
            raise ValueError(
                f"aircraft.integration_hz ({self.aircraft.integration_hz}) times fcc.frame_s "
                f"({self.fcc.frame_s}) must be a whole number of integration steps per frame"
            )
        return self

    @property
    def substeps(self) -> int:
        """JSBSim integration steps per lane frame."""
        return round(self.aircraft.integration_hz * self.fcc.frame_s)

    def to_dict(self) -> dict[str, Any]:
        """The resolved scenario as plain data (unset per-lane overrides left out)."""
        return self.model_dump(mode="json", exclude_none=True)

    def sim_key(self) -> str:
        """What the simulation depends on, as a string: equal keys fly equal episodes."""
        data = self.model_dump(mode="json", exclude={"name", "description", "campaign"})
        return json.dumps(data, sort_keys=True)

    def to_toml(self) -> str:
        """The resolved scenario as a TOML document that :func:`load_scenario` reads back equal."""
        return tomli_w.dumps(self.to_dict())

    def with_updates(self, updates: dict[str, Any]) -> Scenario:
        """A copy with dotted-key updates applied and validated, e.g. ``{"fcc.max_delay_s": 0}``."""
        data = self.model_dump()
        for dotted, value in updates.items():
            node = data
            *parents, leaf = dotted.split(".")
            for p in parents:
                node = node.setdefault(p, {})
            node[leaf] = value
        return Scenario.model_validate(data)


def _format_errors(source: str, err: ValidationError) -> str:
    lines = [f"{source}: invalid scenario"]
    for e in err.errors():
        key = ".".join(str(p) for p in e["loc"]) or "(top level)"
        if e["type"] == "extra_forbidden":
            lines.append(f"  - key '{key}': unknown key (check the spelling; see scenarios/a320_landing.toml for every key)")
            continue
        value = e.get("input")
        shown = repr(value) if not isinstance(value, dict) else "a table"
        lines.append(f"  - key '{key}': value {shown}: {e['msg']}")
    return "\n".join(lines)


def scenario_from_dict(data: dict[str, Any], source: str = "<scenario>") -> Scenario:
    """Validate a parsed scenario mapping; raise :class:`ScenarioError` naming ``source``."""
    try:
        return Scenario.model_validate(data)
    except ValidationError as err:
        raise ScenarioError(_format_errors(source, err)) from None


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a TOML scenario file.

    Raises:
        ScenarioError: the file is missing, is not TOML, or holds a bad key or value.
    """
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise ScenarioError(f"{path}: scenario file not found") from None
    except (OSError, UnicodeDecodeError) as err:
        raise ScenarioError(f"{path}: cannot read scenario file ({err})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ScenarioError(f"{path}: not valid TOML: {err}") from None
    return scenario_from_dict(data, str(path))
