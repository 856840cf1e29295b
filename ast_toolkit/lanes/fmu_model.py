"""What makes an FMU a lane: the checks of its model description, before anything is instantiated.

:class:`~ast_toolkit.lanes.fmu.FmuLaw` runs :func:`check_fmu` and :func:`check_starts` on an FMU's
bytes; this module reads them with fmpy and loads nothing.

What is checked (:meth:`FmuLaw.from_bytes <ast_toolkit.lanes.fmu.FmuLaw.from_bytes>`); each failure is one
:class:`FmuError` line that starts with the FMU's path as the scenario names it:

* the file: a zip archive with a ``modelDescription.xml`` that parses; FMI version 2.0 or 3.x; a
  co-simulation interface; a binary for this platform (the message names the platforms it has);
* the toolkit's signals (:data:`TOOLKIT_SIGNALS`), each under its own name or the FMU variable the
  scenario maps it to: the four samples are Real inputs (Float64 in FMI 3.0), ``order_deg`` a Real
  output, ``trim_order_deg`` a Real parameter or input; the optional ``mode`` (an Integer or Real
  output), ``integrator_deg`` (a Real output) and ``force_mode`` (an Integer input) are used where
  they exist. A missing variable, a wrong causality or a wrong type names the variable;
* the start values the scenario gives: each names a parameter of the FMU (not the trim, which every
  episode sets) and has that parameter's type;
* the step: a ``DefaultExperiment stepSize`` must equal the lane's frame, an FMI 3.0
  ``fixedInternalStepSize`` must divide it (one ``doStep`` is one frame);
* last, fmpy's own validation of the model description against the standard's schema.
"""

from __future__ import annotations

import ctypes
import hashlib
import io
import math
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any
from xml.etree import ElementTree as ET

import fmpy
from fmpy.model_description import ModelVariable

from ast_toolkit.lanelaw import LawError

__all__ = ["FMI2_ACCESS", "FMI3_ACCESS", "NO_MAPPING", "SAMPLE_SIGNALS", "TOOLKIT_SIGNALS", "FmuError", "FmuSpec",
           "Signal", "StartValue", "check_fmu", "check_start_value", "check_starts", "one_line", "platform_dir",
           "python_value"]

StartValue = float | int | bool | str

REAL_TYPES = ("Real", "Float64")
INTEGER_TYPES = ("Integer", "Int32")
NO_MAPPING: Mapping[str, Any] = MappingProxyType({})


class FmuError(LawError):
    """An FMU that cannot be flown as a lane: one line, ``<source>: <variable or cause>``."""


@dataclass(frozen=True)
class Signal:
    """A signal the harness exchanges with a lane law.

    Attributes:
        name: the toolkit's name (and the FMU variable's, unless the scenario maps it to another).
        causalities: the causalities the FMU variable may have.
        types: the FMI types it may have (FMI 2.0 and FMI 3.0 names).
        required: whether every FMU must have it.
        description: what it is, with its unit.
    """

    name: str
    causalities: tuple[str, ...]
    types: tuple[str, ...]
    required: bool
    description: str


#: The toolkit's signals: name -> what the FMU variable must be.
TOOLKIT_SIGNALS: Mapping[str, Signal] = MappingProxyType({s.name: s for s in (
    Signal("u_dps", ("input",), REAL_TYPES, True, "the pitch-rate set-point sample, deg/s"),
    Signal("q_dps", ("input",), REAL_TYPES, True, "the pitch-rate sample, deg/s"),
    Signal("ra_ft", ("input",), REAL_TYPES, True, "the radio-altitude sample, ft"),
    Signal("strut_ft", ("input",), REAL_TYPES, True, "the main-strut compression sample, ft"),
    Signal("order_deg", ("output",), REAL_TYPES, True, "the elevator order, deg, JSBSim sign"),
    Signal("trim_order_deg", ("parameter", "input"), REAL_TYPES, True,
           "the trim elevator an episode starts with, deg, JSBSim sign"),
    Signal("mode", ("output",), INTEGER_TYPES + REAL_TYPES, False, "the lane mode (0 FLIGHT, 1 FLARE, 2 GROUND)"),
    Signal("integrator_deg", ("output",), REAL_TYPES, False, "the integrator, deg"),
    Signal("force_mode", ("input",), INTEGER_TYPES, False,
           "the mode to run in (-1: the law's own mode logic; 0, 1, 2: that mode)"),
)})
SAMPLE_SIGNALS = ("u_dps", "q_dps", "ra_ft", "strut_ft")

# The range of a start value of each FMI integer type.
INT_RANGES = {
    "Integer": (-(2**31), 2**31 - 1), "Enumeration": (-(2**31), 2**31 - 1),
    "Int8": (-(2**7), 2**7 - 1), "UInt8": (0, 2**8 - 1), "Int16": (-(2**15), 2**15 - 1), "UInt16": (0, 2**16 - 1),
    "Int32": (-(2**31), 2**31 - 1), "UInt32": (0, 2**32 - 1), "Int64": (-(2**63), 2**63 - 1),
    "UInt64": (0, 2**64 - 1),
}
# The outputs a lane reads, per FMI type: the get function's suffix and the buffer's ctypes type (FMI 3.0
# Booleans are read as bytes, so they come back as 0/1; String and Binary outputs are not read).
FMI2_ACCESS = {
    "Real": ("Real", ctypes.c_double), "Integer": ("Integer", ctypes.c_int),
    "Enumeration": ("Integer", ctypes.c_int), "Boolean": ("Boolean", ctypes.c_int),
}
FMI3_ACCESS = {
    "Float64": ("Float64", ctypes.c_double), "Float32": ("Float32", ctypes.c_float),
    "Int8": ("Int8", ctypes.c_int8), "UInt8": ("UInt8", ctypes.c_uint8), "Int16": ("Int16", ctypes.c_int16),
    "UInt16": ("UInt16", ctypes.c_uint16), "Int32": ("Int32", ctypes.c_int32), "UInt32": ("UInt32", ctypes.c_uint32),
    "Int64": ("Int64", ctypes.c_int64), "UInt64": ("UInt64", ctypes.c_uint64),
    "Enumeration": ("Int64", ctypes.c_int64), "Boolean": ("Boolean", ctypes.c_uint8),
}


def python_value(variable: ModelVariable, text: str) -> StartValue:
    """A start attribute as the value it stands for."""
    if variable.type in ("Real", "Float32", "Float64"):
        return float(text)
    if variable.type == "Boolean":
        return text.strip() in ("true", "1")
    if variable.type == "String":
        return text
    return int(text)


def check_start_value(source: str, variable: ModelVariable, value: object) -> StartValue:
    """``value`` as a start value of ``variable``, or an FmuError naming both."""
    kind = variable.type
    if kind in ("Real", "Float32", "Float64"):
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        value = float(value) if ok else value
    elif kind == "Boolean":
        ok = isinstance(value, bool)
    elif kind == "String":
        ok = isinstance(value, str)
    else:
        low, high = INT_RANGES.get(kind, (-(2**63), 2**63 - 1))
        ok = isinstance(value, int) and not isinstance(value, bool) and low <= value <= high
    if not ok:
        raise FmuError(f"{source}: start: {variable.name} = {value!r} does not fit its type {kind}")
    return value  # type: ignore[return-value]


def platform_dir(fmi3: bool) -> str:
    return fmpy.platform_tuple if fmi3 else fmpy.platform


def one_line(err: BaseException) -> str:
    text = " ".join(str(err).split())
    return text or type(err).__name__


@dataclass(frozen=True)
class FmuSpec:
    """What the checks found: everything a lane needs, shared by a law and its with_start copies."""

    source: str
    data_sha256: str
    data: bytes = field(repr=False)
    fmi3: bool
    fmi_version: str
    model_name: str
    model_identifier: str
    guid: str
    variables: dict[str, ModelVariable]  # toolkit signal -> FMU variable (the present ones)
    parameters: dict[str, ModelVariable]  # FMU parameter name -> variable (all but the trim)
    defaults: dict[str, StartValue]  # FMU parameter name -> its start in the model description
    outputs: tuple[tuple[str, ModelVariable], ...]  # (signal name, variable): every numeric output
    can_snapshot: bool
    can_serialize: bool
    once_per_process: bool
    library: str  # the binary's path inside the FMU


def check_fmu(data: bytes, source: str, frame_s: float, mapping: Mapping[str, str]) -> FmuSpec:
    """Everything :meth:`FmuLaw.from_bytes` checks, but the start values."""
    try:
        archive = zipfile.ZipFile(io.BytesIO(data))
    except zipfile.BadZipFile:
        raise FmuError(f"{source}: not an FMU: not a zip archive") from None
    names = set(archive.namelist())
    if "modelDescription.xml" not in names:
        raise FmuError(f"{source}: not an FMU: no modelDescription.xml in the archive")
    try:
        root = ET.fromstring(archive.read("modelDescription.xml"))
    except ET.ParseError as err:
        raise FmuError(f"{source}: modelDescription.xml does not parse: {err}") from None
    version = root.get("fmiVersion") or ""
    if version != "2.0" and not version.startswith("3."):
        raise FmuError(f"{source}: FMI version {version!r} is not supported (2.0 or 3.x)")
    fmi3 = version.startswith("3.")
    try:
        md = fmpy.read_model_description(io.BytesIO(data), validate=False)
    except Exception as err:  # noqa: BLE001 - fmpy raises plain Exceptions on a malformed description
        raise FmuError(f"{source}: modelDescription.xml is not valid: {one_line(err)}") from None
    cs = md.coSimulation
    if cs is None:
        raise FmuError(f"{source}: not a co-simulation FMU (it has "
                       f"{'model exchange' if md.modelExchange else 'no co-simulation interface'} only)")

    unknown = sorted(set(mapping) - set(TOOLKIT_SIGNALS))
    if unknown:
        raise FmuError(f"{source}: variables: {unknown[0]!r} is not a toolkit signal (the signals: "
                       f"{', '.join(TOOLKIT_SIGNALS)})")
    named: dict[str, str] = {}
    for signal in TOOLKIT_SIGNALS:
        name = mapping.get(signal, signal)
        if name in named:
            raise FmuError(f"{source}: variables: {named[name]} and {signal} both name the FMU variable {name!r}")
        named[name] = signal
    by_name = {v.name: v for v in md.modelVariables}
    found: dict[str, ModelVariable] = {}
    for signal in TOOLKIT_SIGNALS.values():
        name = mapping.get(signal.name, signal.name)
        variable = by_name.get(name)
        causalities = " or ".join(signal.causalities)
        article = "an" if causalities[0] in "aeiou" else "a"
        types = " or ".join(t for t in signal.types if (t in ("Float64", "Int32")) == fmi3)
        if variable is None:
            if signal.required or signal.name in mapping:
                raise FmuError(f"{source}: no variable {name!r} (the toolkit's {signal.name}, "
                               f"{signal.description}: {article} {causalities}, {types})")
            continue
        if variable.causality not in signal.causalities:
            raise FmuError(f"{source}: variable {name!r} has causality {variable.causality!r}; the toolkit's "
                           f"{signal.name} must be {article} {causalities}")
        if variable.type not in signal.types:
            raise FmuError(f"{source}: variable {name!r} is {variable.type}; the toolkit's {signal.name} "
                           f"must be {types}")
        if variable.dimensions:
            raise FmuError(f"{source}: variable {name!r} is an array; the toolkit's {signal.name} is a scalar")
        found[signal.name] = variable

    trim = found["trim_order_deg"]
    parameters = {v.name: v for v in md.modelVariables
                  if v.causality == "parameter" and v is not trim and not v.dimensions}
    defaults = {name: python_value(v, v.start) for name, v in parameters.items() if v.start is not None}

    toolkit_of = {v.name: s for s, v in found.items()}
    outputs = []
    for v in md.modelVariables:
        if v.causality != "output" or v.type not in (FMI3_ACCESS if fmi3 else FMI2_ACCESS) or v.dimensions:
            continue
        name = toolkit_of.get(v.name, v.name)
        if name in ("order_deg", "mode", "integrator_deg") and toolkit_of.get(v.name) != name:
            raise FmuError(f"{source}: output {v.name!r} has the name of the toolkit signal {name}, which the "
                           f"scenario maps to {mapping.get(name)!r}")
        outputs.append((name, v))
    outputs.sort(key=lambda item: item[0] != "order_deg")  # the order first: step() returns it

    platform = platform_dir(fmi3)
    library = f"binaries/{platform}/{cs.modelIdentifier}{fmpy.sharedLibraryExtension}"
    if library not in names:
        present = sorted({n.split("/")[1] for n in names if n.startswith("binaries/") and n.count("/") >= 2
                          and not n.endswith("/")})
        has = f"it has binaries for {', '.join(present)}" if present else "it has no binaries (a source-only FMU)"
        raise FmuError(f"{source}: no binary for this platform ({platform}: {library} is missing); {has}")

    step = md.defaultExperiment.stepSize if md.defaultExperiment is not None else None
    if step is not None and not math.isclose(float(step), frame_s, rel_tol=1e-9, abs_tol=0.0):
        raise FmuError(f"{source}: DefaultExperiment stepSize is {step} s but the lane's frame is {frame_s:g} s "
                       "(the lane makes one doStep a frame)")
    fixed = getattr(cs, "fixedInternalStepSize", None) if fmi3 else None
    if fixed is not None:
        ratio = frame_s / float(fixed)
        if round(ratio) < 1 or not math.isclose(ratio, round(ratio), rel_tol=1e-9, abs_tol=0.0):
            raise FmuError(f"{source}: fixedInternalStepSize {fixed} s does not divide the lane's frame "
                           f"{frame_s:g} s")
    if not md.guid:
        raise FmuError(f"{source}: modelDescription.xml has no {'instantiationToken' if fmi3 else 'guid'}")

    try:
        fmpy.read_model_description(io.BytesIO(data), validate=True)
    except fmpy.model_description.ValidationError as err:
        problems = err.problems
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        raise FmuError(f"{source}: modelDescription.xml does not follow the FMI standard: "
                       f"{one_line(Exception(problems[0]))}{more}") from None
    except Exception as err:  # noqa: BLE001 - fmpy's schema check raises plain Exceptions too
        raise FmuError(f"{source}: modelDescription.xml does not follow the FMI standard: {one_line(err)}") from None

    return FmuSpec(source=source, data_sha256=hashlib.sha256(data).hexdigest(), data=data, fmi3=fmi3,
                 fmi_version=version, model_name=md.modelName, model_identifier=cs.modelIdentifier,
                 guid=md.guid, variables=found, parameters=parameters, defaults=defaults, outputs=tuple(outputs),
                 can_snapshot=bool(cs.canGetAndSetFMUstate), can_serialize=bool(cs.canSerializeFMUstate),
                 once_per_process=bool(cs.canBeInstantiatedOnlyOncePerProcess), library=library)


def check_starts(spec: FmuSpec, start: Mapping[str, StartValue]) -> dict[str, StartValue]:
    checked = {}
    trim = spec.variables["trim_order_deg"]
    for name, value in start.items():
        if name == trim.name:
            raise FmuError(f"{spec.source}: start: {name!r} is the trim, which every episode sets (reset)")
        variable = spec.parameters.get(name)
        if variable is None:
            listed = ", ".join(sorted(spec.parameters)) or "none"
            raise FmuError(f"{spec.source}: start: {name!r} is not a parameter of the FMU (its parameters: {listed})")
        checked[name] = check_start_value(spec.source, variable, value)
    return checked
