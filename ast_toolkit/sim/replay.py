"""Replay: fly a trace's episode again from what the file holds alone, and compare bit for bit.

The scenario comes from the ``scenario.toml`` attachment, the policy from the ``policy.json`` spec
(:func:`~ast_toolkit.policies.policy_from_spec`), the seed from the metadata; then
:func:`~ast_toolkit.sim.core.rollout`. Every column of the recorded data array is compared with the
replayed one as raw float64 bits (so ``-0.0`` differs from ``0.0`` and a NaN equals only the same
NaN), and every event by its time's bits, kind and evidence. The comparison names the first frame
and column that differ, and the first event that differs.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass, field

import numpy as np

from ast_toolkit.contract import COLUMNS, Episode, Event
from ast_toolkit.fileio import json_default
from ast_toolkit.lanelaw import LawError, LawIdentity
from ast_toolkit.lanes import lane_law
from ast_toolkit.policies import PolicySpecError, policy_from_spec
from ast_toolkit.sim.core import rollout
from ast_toolkit.traces import Trace, TraceError


@dataclass(frozen=True)
class Difference:
    """Where a replay parts from the record.

    Attributes:
        what: ``data`` (a value), ``frames`` (the episode length), ``columns`` (the column set),
            ``events`` or ``signals`` (a lane law's exposed signal).
        where: a human description, e.g. ``frame 123 (t = 1.230 s), column d_deg``.
        recorded: the recorded value, as text.
        replayed: the replayed value, as text.
        frame: the frame index, for ``data``.
        column: the column name, for ``data``.
        event_index: the index in the event list, for ``events``.
    """

    what: str
    where: str
    recorded: str
    replayed: str
    frame: int | None = None
    column: str | None = None
    event_index: int | None = None

    def __str__(self) -> str:
        return f"{self.where}: recorded {self.recorded}, replayed {self.replayed}"


@dataclass(frozen=True)
class ReplayResult:
    """The outcome of :func:`replay_trace`.

    Attributes:
        trace: the trace replayed.
        episode: the episode flown again.
        d_identical: the whole ``d_deg`` column is identical bit for bit (same length too).
        differences: where the replay parts from the record (first data difference, length,
            columns, first event difference); empty when the replay is identical.
        notes: context for a difference, e.g. a JSBSim version other than the recording's.
    """

    trace: Trace
    episode: Episode
    d_identical: bool
    differences: list[Difference] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def identical(self) -> bool:
        """Every column and every event is identical bit for bit."""
        return not self.differences


def _bits(value: float) -> str:
    return f"{value!r} (0x{struct.unpack('<Q', struct.pack('<d', value))[0]:016x})"


def _event_key(ev: Event) -> tuple[bytes, str, str]:
    return struct.pack("<d", ev.time_s), ev.kind, json.dumps(ev.evidence, sort_keys=True, default=json_default)


def _event_text(ev: Event | None) -> str:
    if ev is None:
        return "no event"
    return f"{ev.kind} at t = {ev.time_s!r} s {json.dumps(ev.evidence, sort_keys=True, default=json_default)}"


def compare_episode(
    columns: tuple[str, ...], data: np.ndarray, events: list[Event], episode: Episode
) -> tuple[bool, list[Difference]]:
    """Compare a recorded episode (columns, (T, C) data, events) with a flown one, bit for bit.

    Returns:
        (whether ``d_deg`` is identical over every frame, the differences found: at most one
        per kind, the first in time).
    """
    diffs: list[Difference] = []
    common = [c for c in columns if c in COLUMNS]
    if set(columns) != set(COLUMNS):
        diffs.append(Difference(
            "columns", "column set",
            f"{len(columns)} columns ({', '.join(sorted(set(columns) - set(COLUMNS))) or 'none'} not replayed)",
            f"{len(COLUMNS)} columns ({', '.join(sorted(set(COLUMNS) - set(columns))) or 'none'} not recorded)",
        ))
    n = min(data.shape[0], episode.frames)
    rec = data[:n, [columns.index(c) for c in common]]
    rep = episode.data[:n, [COLUMNS.index(c) for c in common]]
    differ = rec.view(np.uint64) != rep.view(np.uint64)
    t = data[:, columns.index("t_s")] if "t_s" in columns else None
    if differ.any():
        k, j = (int(i) for i in np.argwhere(differ)[0])
        when = f" (t = {t[k]:.3f} s)" if t is not None else ""
        others = [common[i] for i in np.flatnonzero(differ[k]) if i != j]
        also = f" (also {', '.join(others[:5])}{', ...' if len(others) > 5 else ''} in that frame)" if others else ""
        diffs.append(Difference(
            "data", f"frame {k}{when}, column {common[j]}{also}",
            _bits(float(rec[k, j])), _bits(float(rep[k, j])), frame=k, column=common[j],
        ))
    if data.shape[0] != episode.frames:
        diffs.append(Difference("frames", "episode length", f"{data.shape[0]} frames", f"{episode.frames} frames"))
    d_identical = (
        "d_deg" in common
        and data.shape[0] == episode.frames
        and not differ[:, common.index("d_deg")].any()
    )
    for i in range(max(len(events), len(episode.events))):
        a = events[i] if i < len(events) else None
        b = episode.events[i] if i < len(episode.events) else None
        if a is None or b is None or _event_key(a) != _event_key(b):
            diffs.append(Difference("events", f"event {i}", _event_text(a), _event_text(b), event_index=i))
            break
    return bool(d_identical), diffs


def check_lane_laws(trace: Trace) -> None:
    """Refuse to fly a trace again with lane laws other than those it records.

    The built-in law is the same law in any version of the toolkit (a version change is a note of
    the replay); a plug-in must be the same name and version, an FMU the same model, GUID and bytes.

    Raises:
        TraceError: a lane's law cannot be built here (a plug-in not installed, an FMU neither
            attached nor on disk), or it is not the recorded one; one line naming the lane and both laws.
    """
    recorded = trace.lanes
    for name in ("com", "mon"):
        try:
            here = lane_law(trace.scenario, name).identity
        except LawError as err:
            raise TraceError(f"{trace.path}: the {name.upper()} lane's law cannot be built here: {err}") from None
        rec = recorded.get(name)
        if not isinstance(rec, dict):
            continue  # a trace that does not record its lanes flew the built-in law
        try:
            then = LawIdentity(**{k: str(rec.get(k, "")) for k in LawIdentity.__dataclass_fields__})
        except TypeError:
            raise TraceError(f"{trace.path}: metadata 'lanes' is not a lane-law identity") from None
        same = (then.kind, then.name) == (here.kind, here.name) if here.kind == "builtin" else then.same_law(here)
        if not same:
            raise TraceError(f"{trace.path}: recorded with {name.upper()} running {then.describe()}; this scenario's "
                             f"{name.upper()} runs {here.describe()} here: replay refused")


def compare_signals(recorded: dict[str, np.ndarray], flown: dict[str, np.ndarray]) -> list[Difference]:
    """The first difference between a trace's lane signals and a flown episode's, bit for bit (none
    when the trace records none: older traces)."""
    if not recorded:
        return []
    if sorted(recorded) != sorted(flown):
        return [Difference("signals", "lane signals", ", ".join(sorted(recorded)), ", ".join(sorted(flown)))]
    for key in sorted(recorded):
        a, b = recorded[key], flown[key]
        n = min(len(a), len(b))
        differ = np.flatnonzero(np.ascontiguousarray(a[:n]).view(np.uint64) != np.ascontiguousarray(b[:n]).view(np.uint64))
        if differ.size:
            k = int(differ[0])
            return [Difference("signals", f"frame {k}, signal {key}", _bits(float(a[k])), _bits(float(b[k])), frame=k)]
    return []


def replay_trace(trace: Trace) -> ReplayResult:
    """Fly the trace's episode again from its scenario, policy spec and seed, and compare.

    Raises:
        TraceError: the policy spec names no policy this toolkit knows, or parameters it does not take;
            a lane's law is not the recorded one (:func:`check_lane_laws`).
    """
    try:
        policy = policy_from_spec(trace.policy_spec)
    except PolicySpecError as err:
        raise TraceError(f"{trace.path}: attachment policy.json: {err}") from None
    check_lane_laws(trace)
    episode = rollout(policy, trace.scenario, trace.seed)
    d_identical, diffs = compare_episode(trace.columns, trace.data, trace.events, episode)
    diffs += compare_signals(trace.signals, episode.signals)
    notes = []
    if diffs:
        import jsbsim

        import ast_toolkit

        if trace.jsbsim_version and trace.jsbsim_version != jsbsim.__version__:
            notes.append(f"recorded with JSBSim {trace.jsbsim_version}, replayed with {jsbsim.__version__}")
        if trace.toolkit_version and trace.toolkit_version != ast_toolkit.__version__:
            notes.append(f"recorded with ast_toolkit {trace.toolkit_version}, replayed with {ast_toolkit.__version__}")
    return ReplayResult(trace, episode, d_identical, diffs, notes)
