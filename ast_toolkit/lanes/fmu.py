"""A lane law from an FMU: an FMI 2.0 or 3.0 co-simulation FMU flown as the COM or MON lane.

The FMU follows the FMI standard (Modelica Association), version 2.0 or 3.0, co-simulation. fmpy
reads its ``modelDescription.xml``, extracts it and loads its binary; this module checks that it can
be flown as a lane and drives it once a frame.

What is checked, before anything is instantiated (:meth:`FmuLaw.from_bytes`); each failure is one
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

How a lane runs (:class:`FmuLane`): :meth:`~FmuLane.reset` instantiates the FMU the first time
(``fmi2Reset`` / ``fmi3Reset`` after that), sets the start values and the trim, and enters and exits
initialization at time 0. A frame k is four calls into the FMU's binary, made on ctypes function
pointers with value-reference arrays and value buffers built once: one set of the four samples,
``doStep(k * frame_s, frame_s)``, and one get per output type (Real, Integer, ...), the order among
the Reals. fmpy's high-level ``setReal``/``getReal`` build new ctypes arrays at every call; the lane
uses them only at reset, snapshot and restore. A ``doStep`` (or a set or get in a frame) that
returns an error raises :class:`~ast_toolkit.lanelaw.LaneFault`; a warning is not a fault.

An FMU is extracted once per process and SHA-256 digest, into a cache folder under the system's
temporary folder that is removed when the process exits; its shared library stays loaded for the
life of the process.
"""

from __future__ import annotations

import atexit
import ctypes
import hashlib
import io
import itertools
import math
import os
import shutil
import tempfile
import weakref
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any
from xml.etree import ElementTree as ET

import fmpy
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
from fmpy.fmi2 import defaultCallbacks as _fmpy_fmi2_callbacks
from fmpy.fmi3 import FMU3Slave
from fmpy.model_description import ModelVariable

from ast_toolkit.lanelaw import LaneFault, LawError, LawIdentity

__all__ = ["TOOLKIT_SIGNALS", "FmuError", "FmuLane", "FmuLaw", "FmuSnapshot", "Signal"]

StartValue = float | int | bool | str

_REAL = ("Real", "Float64")
_INTEGER = ("Integer", "Int32")
_STATUS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")
_FMI_WARNING = 1
_FMI_FATAL = 4
_NO_MAPPING: Mapping[str, Any] = MappingProxyType({})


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
    Signal("u_dps", ("input",), _REAL, True, "the pitch-rate set-point sample, deg/s"),
    Signal("q_dps", ("input",), _REAL, True, "the pitch-rate sample, deg/s"),
    Signal("ra_ft", ("input",), _REAL, True, "the radio-altitude sample, ft"),
    Signal("strut_ft", ("input",), _REAL, True, "the main-strut compression sample, ft"),
    Signal("order_deg", ("output",), _REAL, True, "the elevator order, deg, JSBSim sign"),
    Signal("trim_order_deg", ("parameter", "input"), _REAL, True,
           "the trim elevator an episode starts with, deg, JSBSim sign"),
    Signal("mode", ("output",), _INTEGER + _REAL, False, "the lane mode (0 FLIGHT, 1 FLARE, 2 GROUND)"),
    Signal("integrator_deg", ("output",), _REAL, False, "the integrator, deg"),
    Signal("force_mode", ("input",), _INTEGER, False,
           "the mode to run in (-1: the law's own mode logic; 0, 1, 2: that mode)"),
)})
_SAMPLE_SIGNALS = ("u_dps", "q_dps", "ra_ft", "strut_ft")

# The range of a start value of each FMI integer type.
_INT_RANGES = {
    "Integer": (-(2**31), 2**31 - 1), "Enumeration": (-(2**31), 2**31 - 1),
    "Int8": (-(2**7), 2**7 - 1), "UInt8": (0, 2**8 - 1), "Int16": (-(2**15), 2**15 - 1), "UInt16": (0, 2**16 - 1),
    "Int32": (-(2**31), 2**31 - 1), "UInt32": (0, 2**32 - 1), "Int64": (-(2**63), 2**63 - 1),
    "UInt64": (0, 2**64 - 1),
}
# The outputs a lane reads, per FMI type: the get function's suffix and the buffer's ctypes type (FMI 3.0
# Booleans are read as bytes, so they come back as 0/1; String and Binary outputs are not read).
_FMI2_ACCESS = {
    "Real": ("Real", ctypes.c_double), "Integer": ("Integer", ctypes.c_int),
    "Enumeration": ("Integer", ctypes.c_int), "Boolean": ("Boolean", ctypes.c_int),
}
_FMI3_ACCESS = {
    "Float64": ("Float64", ctypes.c_double), "Float32": ("Float32", ctypes.c_float),
    "Int8": ("Int8", ctypes.c_int8), "UInt8": ("UInt8", ctypes.c_uint8), "Int16": ("Int16", ctypes.c_int16),
    "UInt16": ("UInt16", ctypes.c_uint16), "Int32": ("Int32", ctypes.c_int32), "UInt32": ("UInt32", ctypes.c_uint32),
    "Int64": ("Int64", ctypes.c_int64), "UInt64": ("UInt64", ctypes.c_uint64),
    "Enumeration": ("Int64", ctypes.c_int64), "Boolean": ("Boolean", ctypes.c_uint8),
}


def _python_value(variable: ModelVariable, text: str) -> StartValue:
    """A start attribute as the value it stands for."""
    if variable.type in ("Real", "Float32", "Float64"):
        return float(text)
    if variable.type == "Boolean":
        return text.strip() in ("true", "1")
    if variable.type == "String":
        return text
    return int(text)


def _check_start_value(source: str, variable: ModelVariable, value: object) -> StartValue:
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
        low, high = _INT_RANGES.get(kind, (-(2**63), 2**63 - 1))
        ok = isinstance(value, int) and not isinstance(value, bool) and low <= value <= high
    if not ok:
        raise FmuError(f"{source}: start: {variable.name} = {value!r} does not fit its type {kind}")
    return value  # type: ignore[return-value]


def _platform_dir(fmi3: bool) -> str:
    return fmpy.platform_tuple if fmi3 else fmpy.platform


def _one_line(err: BaseException) -> str:
    text = " ".join(str(err).split())
    return text or type(err).__name__


@dataclass(frozen=True)
class _Spec:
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


class FmuLaw:
    """A checked FMU and its start values: what a scenario's ``fmu = "..."`` lane runs.

    Build one with :meth:`from_bytes`; :meth:`create` makes lanes.

    Attributes:
        identity: what a lane runs, for ``run.json`` and traces (kind ``fmu``).
        parameters: every FMU parameter but the trim: name -> its value (the FMU's start value, or the
            scenario's).
        capabilities: ``snapshot`` (the FMU can get and set its state), ``force_mode`` (it has a
            ``force_mode`` input).
        signals: the names :meth:`FmuLane.observe` returns: every numeric output but the order, with
            ``mode`` and ``integrator_deg`` under the toolkit's names.
        frame_s: the lane frame, s.
    """

    def __init__(self, spec: _Spec, frame_s: float, start: Mapping[str, StartValue]):
        self._spec = spec
        self.frame_s = frame_s
        self._start = dict(start)
        self.identity = LawIdentity("fmu", spec.model_name, spec.fmi_version, spec.guid, spec.data_sha256,
                                    spec.source)
        self.parameters: dict[str, StartValue] = {**spec.defaults, **self._start}
        self.capabilities = {"snapshot": spec.can_snapshot, "force_mode": "force_mode" in spec.variables}
        self.signals: tuple[str, ...] = tuple(name for name, _ in spec.outputs if name != "order_deg")

    @classmethod
    def from_bytes(cls, data: bytes, source: str, *, frame_s: float,
                   variables: Mapping[str, str] = _NO_MAPPING,
                   start: Mapping[str, StartValue] = _NO_MAPPING) -> FmuLaw:
        """Check the FMU ``data`` (the module docstring lists what) and return its law.

        Args:
            data: the FMU file's bytes.
            source: the FMU's path as the scenario names it (it starts every error message).
            frame_s: the lane frame, s: one ``doStep`` of this size per frame.
            variables: toolkit signal name -> the FMU's variable name, where they differ.
            start: FMU parameter name -> its start value for every episode.

        Raises:
            FmuError: the FMU cannot be flown as a lane: one line naming the variable or the cause.
        """
        spec = _check(data, source, frame_s, variables)
        return cls(spec, frame_s, _check_starts(spec, start))

    @property
    def start(self) -> dict[str, StartValue]:
        """The start values the scenario gives: FMU parameter name -> value."""
        return dict(self._start)

    def with_start(self, updates: Mapping[str, StartValue]) -> FmuLaw:
        """The same FMU with the start values ``updates`` on top of this law's (no new extraction).

        Raises:
            FmuError: a name that is not a parameter of the FMU, or a value of the wrong type.
        """
        return FmuLaw(self._spec, self.frame_s, {**self._start, **_check_starts(self._spec, updates)})

    def create(self) -> FmuLane:
        """A new lane running this FMU (instantiated at its first :meth:`FmuLane.reset`)."""
        return FmuLane(self)

    def __repr__(self) -> str:
        return f"FmuLaw({self.identity.describe()}, source={self._spec.source!r}, start={self._start!r})"


def _check(data: bytes, source: str, frame_s: float, mapping: Mapping[str, str]) -> _Spec:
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
        raise FmuError(f"{source}: modelDescription.xml is not valid: {_one_line(err)}") from None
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
    defaults = {name: _python_value(v, v.start) for name, v in parameters.items() if v.start is not None}

    toolkit_of = {v.name: s for s, v in found.items()}
    outputs = []
    for v in md.modelVariables:
        if v.causality != "output" or v.type not in (_FMI3_ACCESS if fmi3 else _FMI2_ACCESS) or v.dimensions:
            continue
        name = toolkit_of.get(v.name, v.name)
        if name in ("order_deg", "mode", "integrator_deg") and toolkit_of.get(v.name) != name:
            raise FmuError(f"{source}: output {v.name!r} has the name of the toolkit signal {name}, which the "
                           f"scenario maps to {mapping.get(name)!r}")
        outputs.append((name, v))
    outputs.sort(key=lambda item: item[0] != "order_deg")  # the order first: step() returns it

    platform = _platform_dir(fmi3)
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
                       f"{_one_line(Exception(problems[0]))}{more}") from None
    except Exception as err:  # noqa: BLE001 - fmpy's schema check raises plain Exceptions too
        raise FmuError(f"{source}: modelDescription.xml does not follow the FMI standard: {_one_line(err)}") from None

    return _Spec(source=source, data_sha256=hashlib.sha256(data).hexdigest(), data=data, fmi3=fmi3,
                 fmi_version=version, model_name=md.modelName, model_identifier=cs.modelIdentifier,
                 guid=md.guid, variables=found, parameters=parameters, defaults=defaults, outputs=tuple(outputs),
                 can_snapshot=bool(cs.canGetAndSetFMUstate), can_serialize=bool(cs.canSerializeFMUstate),
                 once_per_process=bool(cs.canBeInstantiatedOnlyOncePerProcess), library=library)


def _check_starts(spec: _Spec, start: Mapping[str, StartValue]) -> dict[str, StartValue]:
    checked = {}
    trim = spec.variables["trim_order_deg"]
    for name, value in start.items():
        if name == trim.name:
            raise FmuError(f"{spec.source}: start: {name!r} is the trim, which every episode sets (reset)")
        variable = spec.parameters.get(name)
        if variable is None:
            listed = ", ".join(sorted(spec.parameters)) or "none"
            raise FmuError(f"{spec.source}: start: {name!r} is not a parameter of the FMU (its parameters: {listed})")
        checked[name] = _check_start_value(spec.source, variable, value)
    return checked


# -- extraction ---------------------------------------------------------------------------------------

_cache_root: Path | None = None
_cache_pid = -1
_extracted: dict[tuple[str, int], Path] = {}
_instance_slots = itertools.count(1)


def _cache_folder() -> Path:
    """This process's extraction folder (a forked child makes its own)."""
    global _cache_root, _cache_pid
    if _cache_root is None or _cache_pid != os.getpid():
        _cache_root = Path(tempfile.mkdtemp(prefix="ast_toolkit_fmu."))
        _cache_pid = os.getpid()
        _extracted.clear()
        atexit.register(shutil.rmtree, _cache_root, ignore_errors=True)
    return _cache_root


def _extract(spec: _Spec) -> Path:
    """The folder ``spec``'s FMU is extracted to: one per digest, or one per instance for an FMU that
    can be instantiated only once per process (each copy of its library is loaded apart)."""
    root = _cache_folder()
    key = (spec.data_sha256, next(_instance_slots) if spec.once_per_process else 0)
    folder = _extracted.get(key)
    if folder is None:
        folder = root / f"{spec.data_sha256[:20]}-{key[1]}"
        tmp = Path(tempfile.mkdtemp(prefix=".extract.", dir=root))
        fmpy.extract(io.BytesIO(spec.data), unzipdir=tmp)
        os.replace(tmp, folder)
        _extracted[key] = folder
    return folder


# -- logging ----------------------------------------------------------------------------------
# fmpy formats an FMI 2.0 logger's variadic arguments in a native proxy that calls one Python logger for
# the whole process; each lane passes its own componentEnvironment, which routes the message back to it.

_messages: dict[int, str] = {}


def _fmi2_log(environment: int | None, instance_name: bytes, status: int, category: bytes, message: bytes) -> None:
    if status > _FMI_WARNING and message:
        _messages[environment or 0] = message.decode("utf-8", errors="replace")


_fmi2_logger = fmi2CallbackLoggerTYPE(_fmi2_log)


def _fmi3_logger(lane_id: int) -> Any:
    """An FMI 3.0 logMessage callback that keeps a lane's last error message."""

    def log(environment: Any, status: int, category: bytes, message: bytes) -> None:
        if status > _FMI_WARNING and message:
            _messages[lane_id] = message.decode("utf-8", errors="replace")

    return log


def _fmi2_callbacks(environment: int) -> fmi2CallbackFunctions:
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = _fmi2_logger
    callbacks.allocateMemory = _fmpy_fmi2_callbacks.allocateMemory
    callbacks.freeMemory = _fmpy_fmi2_callbacks.freeMemory
    callbacks.componentEnvironment = environment
    from fmpy.logging import addLoggerProxy

    addLoggerProxy(ctypes.byref(callbacks))
    return callbacks


# -- lanes --------------------------------------------------------------------------------------------

_lane_ids = itertools.count(1)


@dataclass(frozen=True)
class FmuSnapshot:
    """A lane's state (:meth:`FmuLane.snapshot`): the FMU's serialized state, or a handle to it where the
    FMU cannot serialize, and the frame count. A serialized state restores into any lane of the same
    FMU; a handle only into the lane that took it."""

    state: bytes | _StateHandle
    frame: int


class _StateHandle:
    """An FMU state held by its instance; freed with it, or when no snapshot refers to it any more."""

    def __init__(self, lane: FmuLane, state: ctypes.c_void_p):
        self.lane_id = lane._id
        self.generation = lane._generation
        self.state = state
        lane._handles.add(self)
        weakref.finalize(self, FmuLane._free_state, weakref.ref(lane), state, lane._generation)


class _Gets:
    """One per-frame get: a value-reference array, its buffer, and the call's arguments."""

    def __init__(self, function: Any, component: ctypes.c_void_p, variables: list[ModelVariable], element: Any,
                 fmi3: bool):
        n = len(variables)
        self.refs = (ctypes.c_uint * n)(*(v.valueReference for v in variables))
        self.values = (element * n)()
        size = ctypes.c_size_t(n)
        self.args = (component, self.refs, size, self.values, size) if fmi3 else (component, self.refs, size,
                                                                                   self.values)
        self.function = function


class FmuLane:
    """One lane running an FMU (see the module docstring); follows :class:`~ast_toolkit.lanelaw.LaneLaw`.

    Built by :meth:`FmuLaw.create`. Call :meth:`reset` before the first :meth:`step` of every episode.

    Attributes:
        capabilities: as the law's: ``snapshot`` and ``force_mode``.
    """

    def __init__(self, law: FmuLaw):
        spec = law._spec
        self.law = law
        self.capabilities = dict(law.capabilities)
        self._spec = spec
        self._source = spec.source
        self._id = next(_lane_ids)
        self._fmi3 = spec.fmi3
        self._prefix = "fmi3" if spec.fmi3 else "fmi2"
        self._frame_s = float(law.frame_s)
        folder = _extract(spec)
        self._library_path = str(folder / spec.library)
        kwargs = {"guid": spec.guid, "unzipDirectory": str(folder), "modelIdentifier": spec.model_identifier,
                  "instanceName": f"{spec.model_identifier}_{self._id}"}
        try:
            if spec.fmi3:
                self._slave: Any = FMU3Slave(**kwargs)
            else:
                self._slave = FMU2Slave(libraryPath=self._library_path, **kwargs)
            raw = ctypes.CDLL(self._library_path)  # the same library: its functions without fmpy's argtypes
        except Exception as err:  # noqa: BLE001 - a binary that does not load is the FMU's fault, one line
            raise FmuError(f"{spec.source}: the binary {spec.library} does not load: {_one_line(err)}") from None
        self._raw = raw
        self._component = ctypes.c_void_p()
        self._instantiated = False
        self._running = False  # initialized, and no step has failed since
        self._generation = 0  # counts instantiations: an FMU state belongs to one
        self._fatal = False
        self._closed = False
        self._k = 0
        self._scratch_state = ctypes.c_void_p()  # where restore() deserializes
        self._handles: weakref.WeakSet[_StateHandle] = weakref.WeakSet()  # the states snapshot() holds

        v = spec.variables
        self._inputs = (ctypes.c_uint * 4)(*(v[s].valueReference for s in _SAMPLE_SIGNALS))
        self._input_values = (ctypes.c_double * 4)()
        self._n4 = ctypes.c_size_t(4)
        self._n1 = ctypes.c_size_t(1)
        self._t = ctypes.c_double(0.0)
        self._h = ctypes.c_double(self._frame_s)
        suffix = "Float64" if spec.fmi3 else "Real"
        self._set_real = getattr(raw, f"{self._prefix}Set{suffix}")
        self._do_step = getattr(raw, f"{self._prefix}DoStep")
        if spec.fmi3:
            self._no_prior = ctypes.c_bool(False)
            self._event = ctypes.c_bool(False)
            self._terminate = ctypes.c_bool(False)
            self._early = ctypes.c_bool(False)
            self._last_time = ctypes.c_double(0.0)
            self._step_args = (self._component, self._t, self._h, self._no_prior, ctypes.pointer(self._event),
                               ctypes.pointer(self._terminate), ctypes.pointer(self._early),
                               ctypes.pointer(self._last_time))
            self._set_args = (self._component, self._inputs, self._n4, self._input_values, self._n4)
        else:
            self._step_args = (self._component, self._t, self._h, ctypes.c_int(0))
            self._set_args = (self._component, self._inputs, self._n4, self._input_values)

        access = _FMI3_ACCESS if spec.fmi3 else _FMI2_ACCESS
        groups: dict[str, list[tuple[str, ModelVariable]]] = {}
        for name, variable in spec.outputs:  # the order first, so it is element 0 of the first group
            groups.setdefault(access[variable.type][0], []).append((name, variable))
        self._gets: list[_Gets] = []
        self._slots: list[tuple[str, Any, int]] = []
        for function_suffix, members in groups.items():
            get = _Gets(getattr(raw, f"{self._prefix}Get{function_suffix}"), self._component,
                        [variable for _, variable in members], access[members[0][1].type][1], spec.fmi3)
            self._gets.append(get)
            self._slots += [(name, get.values, i) for i, (name, _) in enumerate(members) if name != "order_deg"]
        self._order = self._gets[0].values
        self._get_calls = tuple((g.function, g.args) for g in self._gets)

        force = v.get("force_mode")
        if force is not None:
            self._force_ref = (ctypes.c_uint * 1)(force.valueReference)
            self._force_value = (ctypes.c_int32 * 1)(-1)
            self._set_int = getattr(raw, f"{self._prefix}Set{'Int32' if spec.fmi3 else 'Integer'}")
            self._force_args = ((self._component, self._force_ref, self._n1, self._force_value, self._n1)
                                if spec.fmi3 else (self._component, self._force_ref, self._n1, self._force_value))
        self._finalizer = weakref.finalize(self, _release, raw, self._prefix, self._component, self._scratch_state,
                                           self._id)

    # -- the episode ---------------------------------------------------------------------------------

    def reset(self, trim_order_deg: float) -> None:
        """Start an episode holding the trim elevator ``trim_order_deg`` (deg, JSBSim sign), at time 0.

        The first reset instantiates the FMU; later ones reset it (``fmi2Reset`` / ``fmi3Reset``), or
        instantiate it again after a fatal error. The law's start values and the trim are set before
        initialization; a ``force_mode`` input is set to -1 (the law's own mode logic).

        Raises:
            LaneFault: the FMU refuses a call (the message names it and the FMU's own words).
        """
        self._check_open()
        slave, spec = self._slave, self._spec
        self._running = False
        self._messages_clear()
        try:
            if self._instantiated and self._fatal:
                self._free_instance()
            if not self._instantiated:
                self._instantiate()
            else:
                slave.reset()
            if not spec.fmi3:
                slave.setupExperiment(startTime=0.0)
            self._set_starts(trim_order_deg)
            if spec.fmi3:
                slave.enterInitializationMode(startTime=0.0)
            else:
                slave.enterInitializationMode()
            slave.exitInitializationMode()
            self._running = True
        except LaneFault:
            raise
        except Exception as err:  # noqa: BLE001 - fmpy raises FMICallException, or a plain Exception at instantiation
            self._fatal = self._fatal or getattr(err, "status", None) == _FMI_FATAL
            raise LaneFault(f"{self._source}: reset refused: {_one_line(err)}{self._fmu_says()}") from None
        self._k = 0
        self._refresh_outputs("reset")

    def step(self, u_dps: float, q_dps: float, ra_ft: float, strut_ft: float) -> float:
        """Advance one frame on this lane's samples; return the FMU's elevator order, deg.

        Raises:
            LaneFault: the FMU's ``doStep`` (or a set or get of the frame) returned an error.
        """
        values = self._input_values
        values[0] = u_dps
        values[1] = q_dps
        values[2] = ra_ft
        values[3] = strut_ft
        self._t.value = self._k * self._frame_s
        status = self._set_real(*self._set_args)
        if status > _FMI_WARNING:
            self._fault("setting the samples", status)
        status = self._do_step(*self._step_args)
        if status > _FMI_WARNING:
            self._fault("doStep", status)
        if self._fmi3 and (self._terminate.value or self._early.value):
            self._fault("doStep (it asks to terminate the simulation)" if self._terminate.value
                        else "doStep (it returned early)")
        for function, args in self._get_calls:
            status = function(*args)
            if status > _FMI_WARNING:
                self._fault("getting the outputs", status)
        self._k += 1
        return self._order[0]

    def observe(self) -> dict[str, float]:
        """The FMU's outputs after the last step (or reset), but the order: signal name -> value (a
        float, whatever the output's type)."""
        return {name: float(values[i]) for name, values, i in self._slots}

    # -- optional capabilities -----------------------------------------------------------------------

    def snapshot(self) -> FmuSnapshot:
        """The lane's whole state: restore it (as many times as wanted) with :meth:`restore`.

        Raises:
            LawError: the FMU cannot get and set its state, or the lane was never reset.
        """
        self._check_snapshot()
        slave = self._slave
        try:
            state = slave.getFMUstate() if not self._spec.fmi3 else slave.getFMUState()
            if not self._spec.can_serialize:
                return FmuSnapshot(_StateHandle(self, state), self._k)
            try:
                data = slave.serializeFMUstate(state) if not self._spec.fmi3 else slave.serializeFMUState(state)
            finally:
                self._free_state(weakref.ref(self), state, self._generation)
        except LawError:
            raise
        except Exception as err:  # noqa: BLE001 - fmpy raises FMICallException (an Exception) on a refusal
            raise LaneFault(f"{self._source}: getting the FMU state failed: {_one_line(err)}{self._fmu_says()}") from None
        return FmuSnapshot(data, self._k)

    def restore(self, state: FmuSnapshot) -> None:
        """Return to a state :meth:`snapshot` took (of this lane, or of another lane of the same FMU
        where the FMU serializes its state).

        Raises:
            LawError: the FMU cannot set its state, or ``state`` is not a snapshot this lane can take.
        """
        self._check_snapshot()
        if not isinstance(state, FmuSnapshot):
            raise LawError(f"{self._source}: restore() takes an FmuSnapshot, not {type(state).__name__}")
        slave = self._slave
        try:
            if isinstance(state.state, _StateHandle):
                if state.state.lane_id != self._id or state.state.generation != self._generation:
                    raise LawError(f"{self._source}: this snapshot belongs to another lane or instance (the FMU "
                                   "cannot serialize its state, so a snapshot restores only into the instance "
                                   "that took it)")
                handle = state.state.state
            else:
                if self._spec.fmi3:
                    handle = slave.deserializeFMUState(state.state, self._scratch_state)
                else:
                    handle = slave.deSerializeFMUstate(state.state, self._scratch_state)
            if self._spec.fmi3:
                slave.setFMUState(handle)
            else:
                slave.setFMUstate(handle)
        except LawError:
            raise
        except Exception as err:  # noqa: BLE001 - fmpy raises FMICallException (an Exception) on a refusal
            raise LaneFault(f"{self._source}: setting the FMU state failed: {_one_line(err)}{self._fmu_says()}") from None
        self._k = state.frame
        self._refresh_outputs("restore")

    def force_mode(self, mode: int | None) -> None:
        """From the next frame on, run in ``mode`` (0 FLIGHT, 1 FLARE, 2 GROUND), or, with None, return to
        the law's own mode logic. :meth:`reset` returns to the law's own mode logic too.

        Raises:
            LawError: the FMU has no ``force_mode`` input, the lane was never reset, or ``mode`` is not
                None, 0, 1 or 2.
        """
        if not self.capabilities["force_mode"]:
            raise LawError(f"{self._source}: the FMU has no force_mode input (an Integer input)")
        if not self._instantiated:
            raise LawError(f"{self._source}: force_mode() before the first reset()")
        if mode is not None and (isinstance(mode, bool) or mode not in (0, 1, 2)):
            raise LawError(f"{self._source}: force_mode({mode!r}): the mode is None, 0, 1 or 2")
        self._force_value[0] = -1 if mode is None else int(mode)
        if self._set_int(*self._force_args) > _FMI_WARNING:
            raise LaneFault(f"{self._source}: setting force_mode = {self._force_value[0]} was refused"
                            f"{self._fmu_says()}")

    def close(self) -> None:
        """Free the FMU instance (the lane cannot be used after)."""
        if not self._closed:
            self._closed = True
            if self._instantiated and not self._fatal:
                for handle in list(self._handles):
                    self._free_state(weakref.ref(self), handle.state, handle.generation)
                if self._running:
                    getattr(self._raw, f"{self._prefix}Terminate")(self._component)
            self._running = self._instantiated = False
            self._finalizer()

    def __enter__(self) -> FmuLane:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- internals -----------------------------------------------------------------------------------

    def _check_open(self) -> None:
        if self._closed:
            raise LawError(f"{self._source}: the lane is closed")

    def _check_snapshot(self) -> None:
        if not self.capabilities["snapshot"]:
            raise LawError(f"{self._source}: the FMU cannot get and set its state "
                           f"(canGetAndSetFMU{'State' if self._spec.fmi3 else 'state'} is false)")
        if not self._instantiated:
            raise LawError(f"{self._source}: snapshot() or restore() before the first reset()")

    def _instantiate(self) -> None:
        slave = self._slave
        if self._fmi3:
            slave.instantiate(logMessage=_fmi3_logger(self._id))
        else:
            self._callbacks = _fmi2_callbacks(self._id)
            slave.instantiate(callbacks=self._callbacks)
        self._component.value = slave.component
        self._instantiated = True
        self._generation += 1
        self._fatal = False

    def _free_instance(self) -> None:
        getattr(self._raw, f"{self._prefix}FreeInstance")(self._component)
        self._component.value = None
        self._instantiated = False
        self._scratch_state.value = None  # a state of the instance just lost (a fatal error allows no call)
        self._handles.clear()

    def _messages_clear(self) -> None:
        _messages.pop(self._id, None)

    def _fmu_says(self) -> str:
        message = _messages.pop(self._id, None)
        return f" ({' '.join(message.split())})" if message else ""

    def _set_starts(self, trim_order_deg: float) -> None:
        slave, spec, fmi3 = self._slave, self._spec, self._spec.fmi3
        values: dict[str, list[tuple[int, StartValue]]] = {}
        trim = spec.variables["trim_order_deg"]
        items = [(spec.parameters[name], value) for name, value in self.law._start.items()]
        items.append((trim, float(trim_order_deg)))
        force = spec.variables.get("force_mode")
        if force is not None:
            items.append((force, -1))
        for variable, value in items:
            kind = variable.type
            if kind in ("Enumeration",):
                kind = "Int64" if fmi3 else "Integer"
            values.setdefault(kind, []).append((variable.valueReference, value))
        for kind, pairs in values.items():
            method = getattr(slave, f"set{kind}")
            method([vr for vr, _ in pairs], [value for _, value in pairs])

    def _refresh_outputs(self, after: str) -> None:
        for function, args in self._get_calls:
            if function(*args) > _FMI_WARNING:
                raise LaneFault(f"{self._source}: getting the outputs after {after} was refused{self._fmu_says()}")

    def _fault(self, what: str, status: int | None = None) -> None:
        t_s = self._t.value
        self._running = False
        if status is not None:
            self._fatal = status >= _FMI_FATAL
            name = _STATUS[status] if 0 <= status < len(_STATUS) else str(status)
            raise LaneFault(f"{self._source}: {what} at t = {t_s:.6g} s returned {self._prefix}{name}"
                            f"{self._fmu_says()}")
        raise LaneFault(f"{self._source}: {what} at t = {t_s:.6g} s failed{self._fmu_says()}")

    @staticmethod
    def _free_state(lane_ref: weakref.ref, state: ctypes.c_void_p, generation: int) -> None:
        lane = lane_ref()
        if lane is not None and lane._instantiated and lane._generation == generation and state:
            free = getattr(lane._raw, f"{lane._prefix}FreeFMU{'State' if lane._spec.fmi3 else 'state'}")
            free(lane._component, ctypes.byref(state))


def _release(raw: ctypes.CDLL, prefix: str, component: ctypes.c_void_p, scratch: ctypes.c_void_p,
             lane_id: int) -> None:
    """Free a lane's FMU instance and its restore buffer (at close, or when the lane is collected)."""
    _messages.pop(lane_id, None)
    if component.value and scratch.value:
        getattr(raw, f"{prefix}FreeFMU{'State' if prefix == 'fmi3' else 'state'}")(component, ctypes.byref(scratch))
    if component.value:
        getattr(raw, f"{prefix}FreeInstance")(component)
        component.value = None
