"""The scenario models: every key of a scenario file, its meaning, unit, range and default.

They are the one source of truth for every key: its meaning and unit (``description``), its range
(the field's constraints) and its default. The error messages (:mod:`~ast_toolkit.scenario.errors`)
and the documented default file (:mod:`~ast_toolkit.scenario.template`) are written from them.

The models are pydantic models in strict mode: they forbid unknown keys, check types (no number
from a string or a boolean, no boolean from a number), take finite numbers only, refuse control
characters in strings, check ranges and know the aircraft this toolkit has calibrated. Rules
between keys are model validators; they raise the error types of :mod:`~ast_toolkit.scenario.errors`
that name both keys. A :class:`Scenario` is frozen.
"""

from __future__ import annotations

import json
from typing import Any, Literal

import tomli_w
from pydantic import (
    field_validator,
    model_validator,
)
from pydantic_core import PydanticCustomError

from ast_toolkit.requirements import NAME_PATTERN, RequirementError
from ast_toolkit.requirements import parse as parse_formula
from ast_toolkit.scenario.errors import cross_key, requirement_error, validate
from ast_toolkit.scenario.fcc import FccConfig
from ast_toolkit.scenario.fields import SLUG_PATTERN
from ast_toolkit.scenario.fields import declared as _field
from ast_toolkit.scenario.section import Section, check_params

#: Aircraft whose approach configuration, trim and calibration this toolkit knows.
KNOWN_AIRCRAFT = ("A320",)



class AircraftConfig(Section):
    """The aircraft, its configuration and the approach it starts on."""

    model: Literal["A320"] = _field(
        "A320", "JSBSim aircraft model name.",
        note="(The only aircraft whose trim and calibration the toolkit knows.)")
    h_agl_ft: float = _field(1000.0, "Start height above ground, ft.", ge=200.0, le=3000.0)
    vc_kts: float = _field(155.0, "Approach calibrated airspeed, kt.", ge=130.0, le=180.0)
    glide_path_deg: float = _field(3.0, "Glide-path angle, deg (flown descending).", ge=2.0, le=4.5)
    fuel_per_tank_lbs: float = _field(2000.0, "Fuel in each of the two wing tanks, lb.", ge=1000.0, le=20000.0)
    integration_hz: int = _field(
        1000, "JSBSim integration rate, Hz (a multiple of the frame rate).", ge=200, le=4000,
        note="And integration_hz * fcc.frame_s must be a whole number of integration steps per frame.")
    ground_spoiler_delay_s: float = _field(
        0.6, "Main gears on the ground this long, without a break, before the ground spoilers extend "
        "(the spoiler computers' own confirmation of touchdown), s.", ge=0.0, le=5.0,
        note="A bounce that leaves the ground sooner keeps the wings' lift.")
    ground_spoiler_contact_fraction: float = _field(
        0.1, "Share of the ground-spoiler travel extended at once at the first main-gear contact "
        "(partial lift dump), before the delay above confirms the touchdown.", ge=0.0, le=1.0)


class DispersionConfig(Section):
    """Per-episode random perturbation of the initial approach state, drawn from the episode seed
    (normal distributions; 0 = no dispersion)."""

    h_sd_ft: float = _field(0.0, "Standard deviation of the start height, ft.", ge=0.0, le=100.0)
    vc_sd_kts: float = _field(0.0, "Standard deviation of the start airspeed, kt.", ge=0.0, le=5.0)


class OperatorConfig(Section):
    """The nominal pilot / autopilot and autothrust: glide path, flare, touchdown, derotation."""

    glide_gain_fps_per_ft: float = _field(0.1, "Glide-path height error to vertical-speed target, (ft/s)/ft.", ge=0.0, le=1.0)
    hdot_gain: float = _field(0.8, "Vertical-speed error to pitch target, deg/(ft/s).", ge=0.0, le=5.0)
    hdot_int_gain: float = _field(0.06, "Integral of vertical-speed error to pitch target, deg/ft.", ge=0.0, le=2.0)
    pitch_gain_per_s: float = _field(1.5, "Pitch error to pitch-rate command, (deg/s)/deg.", ge=0.0, le=5.0)
    max_pitch_rate_dps: float = _field(3.0, "Operator pitch-rate command limit, deg/s.", gt=0.0, le=10.0)
    flare_ra_ft: float = _field(50.0, "Radio altitude where the operator's flare starts, ft.", ge=10.0, le=150.0)
    flare_tau_s: float = _field(3.0, "Flare exponential time constant, s.", gt=0.0, le=20.0)
    flare_lead_s: float = _field(0.5, "The flare law acts on the radio altitude predicted this far ahead, s.", ge=0.0, le=5.0)
    touchdown_sink_fps: float = _field(1.5, "Sink rate aimed for at touchdown, ft/s.", ge=0.0, le=8.0)
    retard_ra_ft: float = _field(20.0, "Radio altitude where thrust goes to idle, ft.", ge=0.0, le=100.0)
    derotation_rate_dps: float = _field(2.0, "Nose-lowering rate after main-gear touchdown, deg/s.", gt=0.0, le=5.0)
    speed_gain: float = _field(0.05, "Autothrust proportional gain, 1/kt.", ge=0.0, le=1.0)
    speed_int_gain: float = _field(0.01, "Autothrust integral gain, 1/(kt s).", ge=0.0, le=1.0)


class MonitorConfig(Section):
    """The COM/MON comparison monitor on d = |order_COM - order_MON|, the two lanes' elevator orders."""

    threshold_deg: float = _field(4.0, "Discrepancy threshold on d, deg.", gt=0.0, le=30.0)
    confirm_frames: int = _field(5, "Consecutive frames with d above the threshold to trip (the trip is latched).",
                                 ge=1, le=1000)
    on_trip: Literal["stop", "continue"] = _field(
        "stop", 'After a trip: "stop" ends the episode, "continue" flies on with COM alone.')


class OraclesConfig(Section):
    """Limits of the failure oracles."""

    hard_landing_fps: float = _field(10.0, "Sink rate at main-gear touchdown above which a landing is hard, ft/s.",
                                     gt=0.0, le=30.0)
    tail_strike_pitch_deg: float = _field(11.5, "Pitch attitude on the ground above which the tail strikes, deg.",
                                          gt=0.0, le=20.0)
    pitch_min_deg: float = _field(-20.0, "Loss of control below this pitch attitude (airborne), deg.", ge=-90.0, le=0.0)
    pitch_max_deg: float = _field(30.0, "Loss of control above this pitch attitude (airborne), deg.", ge=0.0, le=90.0)
    nz_min_g: float = _field(-1.0, "Loss of control below this load factor (airborne), g.", ge=-5.0, le=1.0)
    nz_max_g: float = _field(2.5, "Loss of control above this load factor (airborne), g.", ge=1.0, le=6.0)
    alpha_max_deg: float = _field(16.0, "Loss of control (stall) above this angle of attack (airborne), deg.",
                                  gt=0.0, le=30.0)
    bounce_min_airborne_s: float = _field(
        0.05, "Main gears off the ground this long after touchdown count as a bounce, s.", ge=0.0, le=2.0)


class AdversaryConfig(Section):
    """How the adversary's action (u, delay) in [-1, 1]^2 enters the system."""

    u_max_dps: float = _field(3.0, "Pitch-rate set-point for action u = 1, deg/s (u = -1 gives minus this).",
                              gt=0.0, le=20.0)
    mode: Literal["add", "replace"] = _field(
        "add", '"add": u is added to the operator\'s set-point; "replace": u replaces it.')
    input_bandwidth_hz: float | None = _field(
        None, "Bandwidth of a first-order low-pass on the adversary's pitch-rate input u before it is added "
        "to or replaces the operator's set-point, Hz; 0 or left out = no filter. Discretised at the lane frame "
        "with the exact zero-order-hold pole a = exp(-2 pi f fcc.frame_s): u_f(k) = a u_f(k-1) + (1 - a) u(k), "
        "u_f = 0 at the start of each episode. The episodes record the policy's action (action_u) and the "
        "filtered input (u_adv_dps).", ge=0.0, le=100.0,
        note="And below the Nyquist frequency 0.5 / fcc.frame_s. A pilot-like input (about 2 Hz) closes the "
        "trivial high-frequency path, to ask what fails without it.", example=2.0)


class EpisodeConfig(Section):
    """When an episode ends (besides a monitor trip with on_trip = "stop", loss of control or a
    simulation fault)."""

    max_time_s: float = _field(90.0, "Hard limit on simulated time, s.", gt=0.0, le=600.0)
    rollout_s: float = _field(5.0, "Ground roll after main-gear touchdown before the episode ends, s.", ge=0.0, le=60.0)


class CampaignConfig(Section):
    """A search campaign (`ast-toolkit run`): the attacker, its candidates and its budget. The command
    line's --agent, --budget, --seed, --workers, --backend and --address override the keys of the
    same meaning."""

    agent: str = _field(
        "portfolio", "Attacker name: one of those `ast-toolkit agents` lists (docs/attackers.md describes "
        "them).",
        min_length=1, max_length=50, pattern=SLUG_PATTERN)
    policy: Literal["mlp", "linear", "fourier", "tone", "event", "square", "pulse", "m3211", "piecewise",
                    "battery"] | None = _field(
        None, 'Candidate policies: "mlp" (closed loop, 322 weights with hidden = 16), "linear" (closed loop, '
        '36 weights), "fourier" (open-loop signal of time, 2 (1 + 2 harmonics) coefficients), "tone" '
        '(amplitude, frequency, delay) or "event" (two phases that start at events: a height, flare entry, '
        "the main-gear contact, a lane's mode change; and the delay: 11 numbers in [-1, 1]), or an input family "
        'engineers test first, started at an event or a height: "square" (square waves and bang-bang from '
        'the lane rate), "pulse" (steps, pulses, doublets), "m3211" (the 3-2-1-1) or "piecewise" (sticky '
        "piecewise-constant over the episode), or \"battery\" (one number naming one of the 139 scripted attacks "
        "engineers fly first; grid search with points = 139 flies each once). Leave out for "
        "the attacker's own default; the portfolio (the default attacker) takes none: each of its arms names "
        "its own.", example="mlp")
    hidden: int = _field(16, "Hidden units of the mlp policy, and of each of the two layers of the SAC actor.",
                         ge=1, le=256)
    harmonics: int = _field(4, "Frequencies of the fourier policy (log-spaced, 0.2 to 45 Hz).", ge=1, le=32)
    parity_input: bool = _field(
        False, 'The closed-loop policies ("mlp", "linear") also see the frame\'s parity (+1 on even frames, -1 on '
        "odd) as one more input, so that a network can alternate at the lane rate (the mlp then has 338 weights "
        "with hidden = 16). The other policies ignore it.")
    episodes: int = _field(300, "Budget in episodes; 0 = no limit (then sim_seconds must be set).",
                           ge=0, le=10_000_000)
    sim_seconds: float = _field(0.0, "Budget in simulated seconds; 0 = no limit.", ge=0.0,
                                note="The campaign stops at the first generation that reaches either budget.")
    objective: Literal["sustained_d", "return", "max_d", "trip", "robustness"] = _field(
        "sustained_d", 'The fitness the attacker maximises. "sustained_d": the largest d held for '
        "monitor.confirm_frames consecutive frames (the monitor trips exactly when it exceeds "
        'monitor.threshold_deg); "return": the sum of d over the episode (the seeds\' extrinsic return); '
        '"max_d": the largest d of one frame; "trip": 1 when the monitor tripped, else 0 (a sparse reward: '
        'no hint until a failure is found); "robustness": minus the robustness of the [[requirements]] (the '
        "least robust of them, or the one campaign.requirement names): positive once one is falsified.")
    requirement: str | None = _field(
        None, 'With objective = "robustness": the one requirement (its name) whose robustness is the fitness; '
        "left out, the least robust of all.", max_length=40, pattern=NAME_PATTERN,
        shape="the name of one of the [[requirements]]", example="no_tail_strike")
    seed: int = _field(0, "Campaign seed: the attacker's generator and every episode's seed derive from it.",
                       ge=0, le=2**31 - 1)
    workers: int = _field(0, 'Rollout worker processes (Ray actors with backend = "ray"); 0 = one per core '
                          "(one per CPU of the Ray cluster).", ge=0, le=512)
    backend: Literal["process", "serial", "ray"] = _field(
        "process", 'Where the rollouts fly: "process" (worker processes on this machine), "serial" (the '
        'campaign\'s own process, one after the other) or "ray" (one Ray actor per worker, on this machine '
        "or across a cluster; needs `pip install 'ast_toolkit[ray]'`). The results are the same on every "
        "backend.")
    address: str | None = _field(
        None, 'The Ray cluster to join with backend = "ray": "HOST:PORT" of its head (the port given to '
        '`ray start --head`, 1 to 65535) or "auto" (the cluster this node belongs to). Leave out to start a '
        "local Ray instance on this machine. Ignored by the other backends.",
        pattern=r"^(auto|\[[0-9A-Fa-f:.]+\]:\d{1,5}|[A-Za-z0-9._-]+:\d{1,5})$", example="head-node:6379",
        shape="HOST:PORT (PORT 1 to 65535) or auto")
    traces_per_generation: int = _field(
        1, "Traces (MCAP, runs/<name>/traces/): writing one costs about 11 % of the time it took to fly the "
        "episode, so these settings decide what logging costs a campaign. Best episodes of each generation "
        "saved as traces.", ge=0, le=1000)
    trace_records_only: bool = _field(
        True, "Save a generation's best only when it beats every earlier episode of the campaign (a new "
        "record of the fitness): the steps of the learning curve. false = the best of every generation.")
    failure_traces: Literal["distinct", "all"] = _field(
        "distinct", '"distinct": save a failing episode only when it is the first with its set of oracles in '
        'its behaviour cell (the behaviour descriptors of docs/attackers.md); "all": save every failing '
        "episode.")
    max_failure_traces: int = _field(
        50, "Failing episodes saved as traces, at most (the first ones found).", ge=0, le=100_000)
    max_record_traces: int = _field(
        100, "Record traces (each generation's best, and each candidate group's best) saved, at most (the "
        "first ones), a count of files.", ge=0, le=100_000)
    params: dict[str, Any] = _field(
        dict, "The attacker's hyper-parameters, by name; each attacker checks its own (an unknown or bad key "
        'is an error naming it). `ast-toolkit agents` lists every attacker\'s keys and defaults. Numbers must '
        "be finite. The default attacker, portfolio, takes arms, a list of tables (agent, policy, params, "
        "share, flat, corners); left out, its arms are those of the example below (uncommented, it flies the same "
        "campaign).",
        example={"arms": [{"agent": "cmaes", "policy": "fourier", "share": 1.0, "flat": "sobol"},
                          {"agent": "cmaes", "policy": "tone", "share": 1.0, "flat": "sobol", "corners": True},
                          {"agent": "random", "policy": "event", "share": 2.0},
                          {"agent": "random", "policy": "square", "share": 1.0},
                          {"agent": "random", "policy": "pulse", "share": 1.0},
                          {"agent": "grid", "policy": "battery", "params": {"points": 139}, "share": 6.0}]})

    @field_validator("address", mode="after")
    @classmethod
    def _port_in_range(cls, value: str | None) -> str | None:
        if value is not None and value != "auto":
            port = int(value.rsplit(":", 1)[1])
            if not 1 <= port <= 65535:
                raise PydanticCustomError("port_range", "the port must be between 1 and 65535 (HOST:PORT or auto)")
        return value

    @field_validator("params", mode="after")
    @classmethod
    def _params_finite(cls, value: dict[str, Any]) -> dict[str, Any]:
        check_params(value)
        return value

    @model_validator(mode="after")
    def _has_a_budget(self) -> CampaignConfig:
        if self.episodes == 0 and self.sim_seconds == 0.0:
            raise cross_key("{0} and {1} are both 0: give the campaign a budget",
                            ("episodes", self.episodes), ("sim_seconds", self.sim_seconds))
        return self


class Requirement(Section):
    """A requirement in Signal Temporal Logic (docs/requirements.md): each [[requirements]] table is one.
    Each is checked on every episode: its robustness is a column of episodes.csv, a negative one is a
    failure."""

    name: str = _field(..., "The requirement's name, in episodes.csv columns (req_<name>_rho, req_<name>_s) "
                       "and reports; unique in the scenario.", min_length=1, max_length=40, pattern=NAME_PATTERN,
                       shape="lower-case letters, digits and '_', starting with a letter")
    formula: str = _field(..., "The STL formula over the episode columns (units in the names), interval bounds in "
                          "seconds of simulated time.", min_length=1, max_length=2000)
    description: str = _field("", "Free text.", max_length=2000)

    @model_validator(mode="after")
    def _formula_parses(self) -> Requirement:
        try:
            parse_formula(self.formula)
        except RequirementError as err:
            raise requirement_error("formula", f"requirement {self.name!r}: {err}") from None
        return self


class Scenario(Section):
    """A whole scenario file, validated and frozen."""

    name: str = _field("scenario", "A short name for reports and run folders.", min_length=1, max_length=100,
                       pattern=SLUG_PATTERN)
    description: str = _field("", "Free text.", max_length=2000)
    aircraft: AircraftConfig = _field(AircraftConfig, "")
    dispersion: DispersionConfig = _field(DispersionConfig, "")
    operator: OperatorConfig = _field(OperatorConfig, "")
    fcc: FccConfig = _field(FccConfig, "")
    monitor: MonitorConfig = _field(MonitorConfig, "")
    oracles: OraclesConfig = _field(OraclesConfig, "")
    adversary: AdversaryConfig = _field(AdversaryConfig, "")
    episode: EpisodeConfig = _field(EpisodeConfig, "")
    campaign: CampaignConfig = _field(CampaignConfig, "")
    requirements: list[Requirement] = _field(list, "")

    @model_validator(mode="after")
    def _requirements_consistent(self) -> Scenario:
        seen: set[str] = set()
        for i, r in enumerate(self.requirements):
            if r.name in seen:
                raise requirement_error(f"requirements.{i}.name", f"requirement name {r.name!r} is used twice: "
                                        "names must be unique (they become episodes.csv columns)")
            seen.add(r.name)
        c = self.campaign
        if c.objective == "robustness" and not self.requirements:
            raise requirement_error("campaign.objective", 'objective "robustness" needs at least one '
                                    "[[requirements]] table")
        if c.requirement is not None and c.requirement not in seen:
            allowed = ", ".join(repr(n) for n in sorted(seen)) or "none: the scenario has no [[requirements]]"
            raise requirement_error("campaign.requirement", f"names no requirement of the scenario "
                                    f"(value {c.requirement!r}; the requirements: {allowed})")
        return self

    @model_validator(mode="after")
    def _substeps_integer(self) -> Scenario:
        steps = self.aircraft.integration_hz * self.fcc.frame_s
        if abs(steps - round(steps)) > 1e-9:
            raise cross_key("{0} times {1} must be a whole number of integration steps per frame",
                            ("aircraft.integration_hz", self.aircraft.integration_hz),
                            ("fcc.frame_s", self.fcc.frame_s))
        return self

    @model_validator(mode="after")
    def _bandwidth_below_nyquist(self) -> Scenario:
        f_hz = self.adversary.input_bandwidth_hz
        if f_hz is not None and f_hz >= 0.5 / self.fcc.frame_s:
            raise cross_key("{0} must be below the Nyquist frequency 0.5 / {1}",
                            ("adversary.input_bandwidth_hz", f_hz), ("fcc.frame_s", self.fcc.frame_s))
        return self

    @property
    def substeps(self) -> int:
        """JSBSim integration steps per lane frame."""
        return round(self.aircraft.integration_hz * self.fcc.frame_s)

    def to_dict(self) -> dict[str, Any]:
        """The resolved scenario as plain data (unset per-lane overrides left out, and the
        requirements when there are none)."""
        return self.model_dump(mode="json", exclude_none=True, exclude=None if self.requirements else {"requirements"})

    def requirement_specs(self) -> tuple[tuple[str, str, str], ...]:
        """The requirements as (name, formula, description) triples, in file order."""
        return tuple((r.name, r.formula, r.description) for r in self.requirements)

    def sim_key(self) -> str:
        """What the simulation depends on, as a string: equal keys fly equal episodes."""
        data = self.model_dump(mode="json", exclude={"name", "description", "campaign", "requirements"})
        return json.dumps(data, sort_keys=True)

    def to_toml(self) -> str:
        """The resolved scenario as a TOML document that :func:`load_scenario` reads back equal."""
        return tomli_w.dumps(self.to_dict())

    def with_updates(self, updates: dict[str, Any], source: str = "<updates>") -> Scenario:
        """A copy with dotted-key updates applied and validated, e.g. ``{"fcc.max_delay_s": 0}``.

        Raises:
            ScenarioError: an update the scenario rules refuse (its ``problems`` name the keys).
        """
        data = self.model_dump()
        for dotted, value in updates.items():
            node = data
            *parents, leaf = dotted.split(".")
            for p in parents:
                node = node.setdefault(p, {})
            node[leaf] = value
        return validate(Scenario, data, source)
