"""The lane-law contract: what a COM or MON lane must do for the harness to fly it.

The harness (:mod:`ast_toolkit.sim.core`) keeps everything around a lane: the frame clock, the
sampling at t (COM) and t + dt (MON), the monitor and the oracles. A lane's law sees only its own
samples, once a frame, and answers with its elevator order. Any implementation that follows the
:class:`LaneLaw` protocol can be flown as either lane: the built-in pitch law
(:mod:`ast_toolkit.lanes.pitch`), a Python plug-in registered under the entry-point group
:data:`ENTRY_POINT_GROUP`, or an FMU (FMI 2.0 or 3.0 co-simulation, :mod:`ast_toolkit.lanes.fmu`).

A law, frame by frame::

    law.reset(trim_order_deg)                      # once an episode, before its first frame
    order_deg = law.step(u_dps, q_dps, ra_ft, strut_ft)   # once a frame, on this lane's samples
    law.observe()                                  # the internal signals it chooses to expose

The samples, each as this lane took it:

* ``u_dps``: the pitch-rate set-point, deg/s (the pilot's command with the adversary's input);
* ``q_dps``: the pitch rate, deg/s;
* ``ra_ft``: the radio altitude of the lower main gear, ft;
* ``strut_ft``: the larger main-strut compression, ft (weight on wheels is the law's own threshold).

The order is in degrees, JSBSim sign (positive = trailing edge down = nose down).

Optional capabilities, each found by its method's presence (:func:`capabilities`):

* ``snapshot() -> state`` and ``restore(state)``: the lane's whole state, opaque to the harness; the
  attribution's state factor needs them;
* ``force_mode(mode)``: from the next frame on, the law runs in ``mode`` (a :class:`~ast_toolkit.contract.Mode`
  value) instead of its own mode logic, with the mode change's own resets, until ``force_mode(None)``;
  the attribution's mode factor needs it.

:meth:`LaneLaw.observe` returns a mapping of signal name -> number. Two names have a meaning the
harness knows: ``mode`` (a :class:`~ast_toolkit.contract.Mode` value) and ``integrator_deg``; they
fill the episode's ``<lane>_mode`` and ``<lane>_integrator_deg`` columns (NaN where a law does not
expose them). Every exposed signal goes into the trace (``/fcc/signals``).

A step that cannot be computed (an FMU whose ``doStep`` fails) raises :class:`LaneFault`: the harness
ends the episode, invalid, with reason ``lane_fault``; it is never a finding. An order that is not a
finite number on finite samples counts as one.

A plug-in is an object registered in the entry-point group :data:`ENTRY_POINT_GROUP` under the law's
name, following :class:`LawPlugin`: it validates its own parameter table and creates lanes. A
scenario names it (``[fcc.com] law = "mylaw"``), never a module path.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass
from importlib import metadata
from typing import Any, Protocol, runtime_checkable

#: The entry-point group of the lane-law plug-ins.
ENTRY_POINT_GROUP = "ast_toolkit.lane_laws"
#: The name of the built-in pitch law (registered in that group by this package).
BUILTIN_LAW = "pitch"
#: A lane's samples, in the order :meth:`LaneLaw.step` takes them.
SAMPLES = ("u_dps", "q_dps", "ra_ft", "strut_ft")
#: The capabilities :func:`capabilities` reports.
CAPABILITIES = ("snapshot", "force_mode")


class LaneFault(RuntimeError):
    """A lane could not compute its step (the episode becomes invalid, reason ``lane_fault``)."""


class LawError(ValueError):
    """A lane law that cannot be used as the scenario asks: one line naming the law and the cause."""


@runtime_checkable
class LaneLaw(Protocol):
    """One lane's law (see the module docstring)."""

    def reset(self, trim_order_deg: float) -> None:
        """Start an episode holding the trim elevator ``trim_order_deg`` (deg, JSBSim sign)."""

    def step(self, u_dps: float, q_dps: float, ra_ft: float, strut_ft: float) -> float:
        """Advance one frame on this lane's samples; return its elevator order, deg."""

    def observe(self) -> Mapping[str, float]:
        """The internal signals the law exposes, after the last step (or the reset)."""


class LawPlugin(Protocol):
    """What a plug-in registered under :data:`ENTRY_POINT_GROUP` provides.

    Attributes:
        version: the law's version, recorded with every run and trace (the distribution's version
            when the plug-in has none).
    """

    version: str

    def validate(self, params: Mapping[str, Any]) -> Mapping[str, Any]:
        """The resolved parameters (defaults filled in) of the table ``params``.

        Raises:
            ValueError: a key or value the law refuses; the message names it and what is allowed.
        """

    def create(self, params: Mapping[str, Any], frame_s: float) -> LaneLaw:
        """A new lane running the law with the resolved ``params`` at the frame ``frame_s`` (s)."""


@dataclass(frozen=True)
class LawIdentity:
    """What a lane ran, as recorded in ``run.json`` and in traces.

    Attributes:
        kind: ``builtin``, ``plugin`` or ``fmu``.
        name: the law's registered name, or the FMU's model name.
        version: the plug-in's version, or the FMU's FMI version (``2.0``, ``3.0``).
        guid: the FMU's GUID (FMI 2.0) or instantiation token (FMI 3.0); empty otherwise.
        sha256: the FMU file's SHA-256; empty otherwise.
        source: where it came from: the entry point (``module:attr``) or the FMU's path as the
            scenario names it.
    """

    kind: str
    name: str
    version: str
    guid: str = ""
    sha256: str = ""
    source: str = ""

    def to_dict(self) -> dict[str, str]:
        return asdict(self)

    def same_law(self, other: LawIdentity) -> bool:
        """Whether ``other`` runs the same law: kind, name, version, GUID and digest (not the source)."""
        a, b = self.to_dict(), other.to_dict()
        a.pop("source")
        b.pop("source")
        return a == b

    def describe(self) -> str:
        """One line: ``plug-in mylaw 1.2`` or ``FMU PitchLaw (sha256 1a2b3c4d...)``."""
        if self.kind == "fmu":
            return f"FMU {self.name} (FMI {self.version}, sha256 {self.sha256[:16]})"
        return f"{'built-in law' if self.kind == 'builtin' else 'plug-in'} {self.name} {self.version}"


def capabilities(law: object) -> dict[str, bool]:
    """Which optional capabilities ``law`` has: ``snapshot`` (snapshot and restore) and ``force_mode``."""
    can = getattr(law, "capabilities", None)
    if isinstance(can, Mapping):  # a law whose methods exist but may refuse (an FMU) says so itself
        return {k: bool(can.get(k, False)) for k in CAPABILITIES}
    return {"snapshot": callable(getattr(law, "snapshot", None)) and callable(getattr(law, "restore", None)),
            "force_mode": callable(getattr(law, "force_mode", None))}


def registered_laws() -> dict[str, metadata.EntryPoint]:
    """The lane laws installed: name -> entry point, in the group :data:`ENTRY_POINT_GROUP`."""
    return {ep.name: ep for ep in metadata.entry_points(group=ENTRY_POINT_GROUP)}


def load_plugin(name: str) -> tuple[LawPlugin, LawIdentity]:
    """The registered plug-in ``name`` and its identity.

    Raises:
        LawError: no law of that name is registered (the message lists the registered ones), or
            loading it fails.
    """
    laws = registered_laws()
    ep = laws.get(name)
    if ep is None:
        listed = ", ".join(repr(n) for n in sorted(laws)) or "none"
        raise LawError(f"lane law {name!r} is not registered (entry-point group {ENTRY_POINT_GROUP!r}; "
                       f"registered: {listed})")
    try:
        plugin = ep.load()
    except Exception as err:  # noqa: BLE001 - a plug-in that does not import is the user's file, one line
        raise LawError(f"lane law {name!r} ({ep.value}) does not load: {type(err).__name__}: {err}") from None
    version = getattr(plugin, "version", None)
    if not isinstance(version, str) or not version:
        version = ep.dist.version if ep.dist is not None else "unknown"
    for method in ("validate", "create"):
        if not callable(getattr(plugin, method, None)):
            raise LawError(f"lane law {name!r} ({ep.value}) has no {method}() method: a plug-in provides "
                           "validate(params) and create(params, frame_s)")
    kind = "builtin" if name == BUILTIN_LAW and ep.value.startswith("ast_toolkit.") else "plugin"
    return plugin, LawIdentity(kind, name, version, source=ep.value)
