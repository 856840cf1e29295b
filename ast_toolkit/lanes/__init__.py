"""The lanes of the flight-control computer: the law each runs, as the scenario names it.

* :mod:`~ast_toolkit.lanes.pitch`: the built-in pitch law (:class:`Lane`) and the COM/MON
  :class:`Monitor`;
* :mod:`~ast_toolkit.lanes.fmu`: a lane running an FMU (FMI 2.0 or 3.0 co-simulation, through fmpy).

:func:`lane_law` turns a scenario's ``[fcc.com]`` or ``[fcc.mon]`` into a :class:`LawBuild`: the
lane's law resolved, checked, identified (:class:`~ast_toolkit.lanelaw.LawIdentity`), with its
declared parameters and capabilities, and a way to create instances. A lane runs

* the built-in law, with ``[fcc.lane]`` and the lane's own overrides, when the table names no law;
* the plug-in registered under ``law`` (entry-point group ``ast_toolkit.lane_laws``), with the
  parameter table ``params``, which the plug-in validates;
* the FMU at ``fmu``, its bytes checked against ``fmu_sha256``, with the variable map ``variables``
  and the start values ``start``.

FMU bytes are kept in this process by digest (:func:`provide_fmu`), so a lane can be built where the
file is not: in a Ray actor the campaign sent them to, or from a trace that carries them.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from ast_toolkit.lanelaw import (
    BUILTIN_LAW,
    LaneLaw,
    LawError,
    LawIdentity,
    capabilities,
    load_plugin,
)
from ast_toolkit.lanes.pitch import PITCH_LAW, Lane, Monitor
from ast_toolkit.scenario import LaneParams, Scenario

__all__ = ["Lane", "LawBuild", "Monitor", "fmu_payload", "lane_law", "lane_laws", "mode_integrator", "provide_fmu",
           "signal_reader"]

LaneName = Literal["com", "mon"]

_FMU_BYTES: dict[str, bytes] = {}


@dataclass(frozen=True)
class LawBuild:
    """One lane's law, resolved from the scenario.

    Attributes:
        lane: ``com`` or ``mon``.
        identity: what the lane runs (recorded in ``run.json`` and traces).
        parameters: the law's declared parameters and their values (the built-in law's
            :class:`~ast_toolkit.scenario.LaneParams`, a plug-in's validated table, an FMU's parameters
            with their start values).
        capabilities: the optional capabilities of its lanes (``snapshot``, ``force_mode``).
        signals: the names its lanes' ``observe()`` returns.
        builtin: the lane runs the built-in law (:class:`~ast_toolkit.lanes.pitch.Lane`).
    """

    lane: str
    identity: LawIdentity
    parameters: Mapping[str, Any]
    capabilities: Mapping[str, bool]
    signals: tuple[str, ...]
    builtin: bool
    _create: Callable[[Mapping[str, Any]], LaneLaw] = field(repr=False, compare=False)

    def create(self) -> LaneLaw:
        """A new lane running this law (its own state; an FMU lane is its own instance)."""
        return self._create(self.parameters)

    def create_with(self, updates: Mapping[str, Any]) -> LaneLaw:
        """A new lane running this law with some parameters changed (the attribution's parameter
        factors)."""
        return self._create({**self.parameters, **updates})

    def describe(self) -> str:
        return f"{self.lane.upper()}: {self.identity.describe()}"


def provide_fmu(data: bytes, sha256: str | None = None) -> str:
    """Keep an FMU's bytes in this process under their digest; return the digest.

    Raises:
        LawError: ``sha256`` is given and is not the bytes' digest.
    """
    digest = hashlib.sha256(data).hexdigest()
    if sha256 is not None and sha256 != digest:
        raise LawError(f"FMU bytes received with SHA-256 {digest}, expected {sha256}")
    _FMU_BYTES[digest] = data
    return digest


def _fmu_bytes(path: str, sha256: str | None, key: str) -> tuple[bytes, str]:
    if sha256 is not None and sha256 in _FMU_BYTES:
        return _FMU_BYTES[sha256], sha256
    try:
        data = Path(path).read_bytes()
    except OSError as err:
        raise LawError(f"{path}: cannot read the FMU of {key} ({err.strerror or err})") from None
    digest = hashlib.sha256(data).hexdigest()
    if sha256 is not None and digest != sha256:
        raise LawError(f"{path}: the FMU of {key} has SHA-256 {digest}, the scenario names {sha256}")
    _FMU_BYTES[digest] = data
    return data, digest


def fmu_payload(scenario: Scenario) -> dict[str, bytes]:
    """The bytes of the scenario's FMUs by digest (what a worker without the files needs)."""
    out = {}
    for name in ("com", "mon"):
        table = getattr(scenario.fcc, name)
        if table.fmu is not None:
            data, digest = _fmu_bytes(table.fmu, table.fmu_sha256, f"fcc.{name}")
            out[digest] = data
    return out


_BUILDS: dict[tuple[str, str], LawBuild] = {}


def lane_law(scenario: Scenario, lane: LaneName) -> LawBuild:
    """The law of ``lane`` in ``scenario``, resolved and checked (cached per scenario and lane).

    Raises:
        LawError: the law is not registered or refuses its parameters, or the FMU is missing,
            corrupt or does not fit (:class:`~ast_toolkit.lanes.fmu.FmuError`); one line naming the key.
    """
    key = (scenario.sim_key(), lane)
    if key not in _BUILDS:
        _BUILDS[key] = _build(scenario, lane)
    return _BUILDS[key]


def lane_laws(scenario: Scenario) -> dict[str, LawBuild]:
    """Both lanes' laws, COM first (see :func:`lane_law`)."""
    return {name: lane_law(scenario, name) for name in ("com", "mon")}


def _build(scenario: Scenario, lane: LaneName) -> LawBuild:
    fcc = scenario.fcc
    table = getattr(fcc, lane)
    frame_s = fcc.frame_s
    key = f"fcc.{lane}"
    if table.fmu is not None:
        from ast_toolkit.lanes.fmu import FmuLaw  # fmpy is loaded only for a scenario that flies an FMU

        data, _ = _fmu_bytes(table.fmu, table.fmu_sha256, key)
        law = FmuLaw.from_bytes(data, table.fmu, frame_s=frame_s, variables=table.variables or {},
                                start=table.start or {})

        def create_fmu(params: Mapping[str, Any]) -> LaneLaw:
            changed = {k: v for k, v in params.items() if law.parameters.get(k) != v}
            return (law.with_start(changed) if changed else law).create()

        return LawBuild(lane, law.identity, dict(law.parameters), dict(law.capabilities), tuple(law.signals),
                        False, create_fmu)
    if table.builtin:
        plugin, identity = PITCH_LAW, LawIdentity("builtin", BUILTIN_LAW, PITCH_LAW.version,
                                                  source="ast_toolkit.lanes.pitch:PITCH_LAW")
        params = fcc.lane_params(lane).model_dump()

        def create_builtin(p: Mapping[str, Any]) -> LaneLaw:
            return Lane(LaneParams.model_validate(dict(p)), frame_s)

        probe = create_builtin(params)
        return LawBuild(lane, identity, params, capabilities(probe), tuple(probe.observe()), True, create_builtin)
    plugin, identity = load_plugin(table.law)
    try:
        params = dict(plugin.validate(dict(table.params or {})))
    except ValueError as err:
        raise LawError(f"{key}.params: lane law {table.law!r} refuses its parameters: {err}") from None
    except Exception as err:  # noqa: BLE001 - the plug-in's own failure, named, one line
        raise LawError(f"{key}.params: lane law {table.law!r} failed validating its parameters: "
                       f"{type(err).__name__}: {err}") from None

    def create_plugin(p: Mapping[str, Any]) -> LaneLaw:
        return plugin.create(dict(p), frame_s)

    try:
        probe = create_plugin(params)
        probe.reset(0.0)
        signals = tuple(probe.observe())
    except Exception as err:  # noqa: BLE001
        raise LawError(f"{key}: lane law {table.law!r} cannot create a lane: {type(err).__name__}: {err}") from None
    for method in ("reset", "step", "observe"):
        if not callable(getattr(probe, method, None)):
            raise LawError(f"{key}: lane law {table.law!r} creates a lane without {method}(): a lane provides "
                           "reset(trim_order_deg), step(u_dps, q_dps, ra_ft, strut_ft) and observe()")
    return LawBuild(lane, identity, params, capabilities(probe), signals, False, create_plugin)


# -- reading a lane's signals, frame by frame ------------------------------------------------------

_NAN = math.nan


def signal_reader(law: LaneLaw, names: tuple[str, ...]):
    """(a function giving the lane's exposed signals after its step, in the order of ``names``;
    the positions of ``mode`` and ``integrator_deg`` among them, or -1): the built-in lane's
    attributes are read directly, any other law's ``observe()`` (NaN for a name it gave none of)."""
    keys = (names.index("mode") if "mode" in names else -1,
            names.index("integrator_deg") if "integrator_deg" in names else -1)
    if type(law) is Lane and names == ("mode", "integrator_deg", "bias_deg", "flare_time_s", "wow_frames",
                                       "air_frames"):
        return (lambda: (float(law.mode), law.integrator_deg, law.bias_deg, law.flare_time_s,
                         float(law.wow_frames), float(law.air_frames))), keys
    observe = law.observe

    def read() -> tuple[float, ...]:
        o = observe()
        return tuple(float(o.get(n, _NAN)) for n in names)

    return read, keys


def mode_integrator(values: tuple[float, ...], keys: tuple[int, int]) -> tuple[float, float]:
    """(mode, integrator) among a lane's signals (NaN where the law does not expose one)."""
    return (values[keys[0]] if keys[0] >= 0 else _NAN), (values[keys[1]] if keys[1] >= 0 else _NAN)
