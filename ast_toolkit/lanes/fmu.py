"""A lane law from an FMU: an FMI 2.0 or 3.0 co-simulation FMU flown as the COM or MON lane.

The FMU follows the FMI standard (Modelica Association), version 2.0 or 3.0, co-simulation. fmpy
reads its ``modelDescription.xml``, extracts it and loads its binary; this module checks that it can
be flown as a lane and drives it once a frame.

The checks an FMU passes before it is flown are in :mod:`ast_toolkit.lanes.fmu_model`
(:func:`~ast_toolkit.lanes.fmu_model.check_fmu`); each failure is one :class:`FmuError` line that
starts with the FMU's path as the scenario names it.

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

import ctypes
import itertools
import weakref
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave
from fmpy.model_description import ModelVariable

from ast_toolkit.lanelaw import LaneFault, LawError, LawIdentity
from ast_toolkit.lanes.fmu_model import (
    FMI2_ACCESS,
    FMI3_ACCESS,
    NO_MAPPING,
    SAMPLE_SIGNALS,
    TOOLKIT_SIGNALS,
    FmuError,
    FmuSpec,
    Signal,
    StartValue,
    check_fmu,
    check_starts,
    one_line,
)
from ast_toolkit.lanes.fmu_process import FMI_WARNING, extract, fmi2_callbacks, fmi3_logger, messages

__all__ = ["TOOLKIT_SIGNALS", "FmuError", "FmuLane", "FmuLaw", "FmuSnapshot", "Signal"]

_STATUS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")
_FMI_FATAL = 4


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

    def __init__(self, spec: FmuSpec, frame_s: float, start: Mapping[str, StartValue]):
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
                   variables: Mapping[str, str] = NO_MAPPING,
                   start: Mapping[str, StartValue] = NO_MAPPING) -> FmuLaw:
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
        spec = check_fmu(data, source, frame_s, variables)
        return cls(spec, frame_s, check_starts(spec, start))

    @property
    def start(self) -> dict[str, StartValue]:
        """The start values the scenario gives: FMU parameter name -> value."""
        return dict(self._start)

    def with_start(self, updates: Mapping[str, StartValue]) -> FmuLaw:
        """The same FMU with the start values ``updates`` on top of this law's (no new extraction).

        Raises:
            FmuError: a name that is not a parameter of the FMU, or a value of the wrong type.
        """
        return FmuLaw(self._spec, self.frame_s, {**self._start, **check_starts(self._spec, updates)})

    def create(self) -> FmuLane:
        """A new lane running this FMU (instantiated at its first :meth:`FmuLane.reset`)."""
        return FmuLane(self)

    def __repr__(self) -> str:
        return f"FmuLaw({self.identity.describe()}, source={self._spec.source!r}, start={self._start!r})"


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
        folder = extract(spec)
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
            raise FmuError(f"{spec.source}: the binary {spec.library} does not load: {one_line(err)}") from None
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
        self._inputs = (ctypes.c_uint * 4)(*(v[s].valueReference for s in SAMPLE_SIGNALS))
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

        access = FMI3_ACCESS if spec.fmi3 else FMI2_ACCESS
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
            raise LaneFault(f"{self._source}: reset refused: {one_line(err)}{self._fmu_says()}") from None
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
        if status > FMI_WARNING:
            self._fault("setting the samples", status)
        status = self._do_step(*self._step_args)
        if status > FMI_WARNING:
            self._fault("doStep", status)
        if self._fmi3 and (self._terminate.value or self._early.value):
            self._fault("doStep (it asks to terminate the simulation)" if self._terminate.value
                        else "doStep (it returned early)")
        for function, args in self._get_calls:
            status = function(*args)
            if status > FMI_WARNING:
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
            raise LaneFault(f"{self._source}: getting the FMU state failed: {one_line(err)}{self._fmu_says()}") from None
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
            raise LaneFault(f"{self._source}: setting the FMU state failed: {one_line(err)}{self._fmu_says()}") from None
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
        if self._set_int(*self._force_args) > FMI_WARNING:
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
            slave.instantiate(logMessage=fmi3_logger(self._id))
        else:
            self._callbacks = fmi2_callbacks(self._id)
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
        messages.pop(self._id, None)

    def _fmu_says(self) -> str:
        message = messages.pop(self._id, None)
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
            if function(*args) > FMI_WARNING:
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
    messages.pop(lane_id, None)
    if component.value and scratch.value:
        getattr(raw, f"{prefix}FreeFMU{'State' if prefix == 'fmi3' else 'state'}")(component, ctypes.byref(scratch))
    if component.value:
        getattr(raw, f"{prefix}FreeInstance")(component)
        component.value = None
