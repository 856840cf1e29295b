"""What a trace records: the format's names, the metadata record built from an episode, and :class:`Trace`.

A trace holds everything needed to look at an episode and to fly it again:

* one per-frame channel, ``/frame``: a protobuf ``Frame`` message per frame
  (:mod:`ast_toolkit.traces.schema`) whose submessages hold every column, ``log_time`` =
  ``publish_time`` = the frame's simulated time in ns, ``sequence`` = the frame index; the events on
  ``/events`` (lossless) and ``/log`` (``foxglove.Log``, for viewers); the signals each lane's law
  exposes on ``/fcc/com/signals`` and ``/fcc/mon/signals`` (JSON, one message a frame);
* attachments: ``scenario.toml`` (the resolved scenario, :meth:`Scenario.to_toml`),
  ``policy.json`` (the policy spec, :meth:`Policy.spec`) and, for each FMU a lane runs, its bytes as
  ``fmu/<sha256>.fmu``, so the trace flies again where the FMU file is not;
* metadata record ``ast_toolkit.trace`` (:func:`metadata_record`): format and version, seed,
  attacker, toolkit and JSBSim versions, each lane's law (``lanes``: the
  :class:`~ast_toolkit.lanelaw.LawIdentity` of COM and MON, as JSON), the columns, the SHA-256 of the
  data array (:func:`data_sha256`) and the episode summary as JSON; ``ast_toolkit.extra`` holds the caller's
  extra metadata (:func:`extra_record`).

The ``/frame`` messages are the data: read back, they give ``Episode.data`` bit for bit, which the
digest, taken from the episode's array when writing, checks on reading. :mod:`~ast_toolkit.traces.write`
writes a trace, :mod:`~ast_toolkit.traces.container` checks the file and
:mod:`~ast_toolkit.traces.decode` reads it back into a :class:`Trace`; the documentation's Traces
page (``docs/traces.md``) describes the format for a user.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import ast_toolkit
from ast_toolkit.contract import AIRCRAFT_COLUMNS, COLUMN_INDEX, COLUMNS, ORACLES, Episode, Event
from ast_toolkit.fileio import json_default
from ast_toolkit.lanes import lane_laws
from ast_toolkit.policies import Policy
from ast_toolkit.scenario import Scenario

FORMAT = "ast_toolkit.trace"
#: 3: the ``/frame`` messages are the data (its digest in the metadata), zstd chunks;
#: 2: one ``/frame`` channel of nested ``Frame`` messages, LZ4 chunks, and the data array again as
#: the raw attachment ``episode_data.f64le``; 1: five flat per-frame channels, and that attachment.
FORMAT_VERSION = 3
METADATA_NAME = "ast_toolkit.trace"
EXTRA_METADATA_NAME = "ast_toolkit.extra"
SCENARIO_ATTACHMENT = "scenario.toml"
POLICY_ATTACHMENT = "policy.json"
#: The data array as raw float64, in traces of formats 1 and 2 (read, checked, never written).
DATA_ATTACHMENT = "episode_data.f64le"
#: An FMU a lane runs is attached as ``fmu/<its SHA-256>.fmu``.
FMU_ATTACHMENT_PREFIX = "fmu/"
#: Channel metadata key: the episode columns a per-frame channel carries, comma-separated, in the
#: order of its message's leaf fields (depth first, in field-number order).
CHANNEL_COLUMNS_KEY = "ast_toolkit.columns"


class TraceError(ValueError):
    """A file that is not a readable trace (missing, truncated, corrupt, foreign); names the file."""


@dataclass(frozen=True)
class Trace:
    """What a trace file holds, read back.

    Attributes:
        path: the file it was read from.
        seed: the episode seed.
        attacker: the name of the attacker that produced the episode (may be empty).
        scenario: the resolved scenario, validated.
        scenario_toml: the scenario attachment's text.
        policy_spec: the policy spec, ``{"kind", "params"}`` (not yet built into a policy).
        columns: the column names of :attr:`data`.
        data: (T, len(columns)) float64 array, the episode's data bit for bit.
        events: every event of the episode, in time order.
        metadata: the ``ast_toolkit.trace`` metadata record (strings).
        extra_metadata: the ``ast_toolkit.extra`` metadata record (strings; empty if none).
        signals: the lanes' exposed signals, ``"<lane>.<name>"`` -> (T,) array (empty in a trace
            that does not record them).
    """

    path: Path
    seed: int
    attacker: str
    scenario: Scenario
    scenario_toml: str
    policy_spec: dict[str, Any]
    columns: tuple[str, ...]
    data: np.ndarray
    events: list[Event]
    metadata: dict[str, str]
    extra_metadata: dict[str, str] = field(default_factory=dict)
    signals: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def trim_elevator_deg(self) -> float | None:
        """The trim elevator the lanes started from, deg (None in a trace that does not record it)."""
        try:
            return float(self.metadata["trim_elevator_deg"])
        except (KeyError, ValueError):
            return None

    @property
    def lanes(self) -> dict[str, dict[str, str]]:
        """Each lane's recorded law identity (``{"com": {...}, "mon": {...}}``; empty in a trace that
        does not record it)."""
        try:
            value = json.loads(self.metadata.get("lanes", "{}"))
        except ValueError:
            return {}
        return value if isinstance(value, dict) else {}

    def __getitem__(self, column: str) -> np.ndarray:
        """The (T,) array of one column, e.g. ``trace["d_deg"]``."""
        try:
            return self.data[:, self.columns.index(column)]
        except ValueError:
            raise KeyError(column) from None

    @property
    def frames(self) -> int:
        return self.data.shape[0]

    @property
    def summary(self) -> dict[str, Any]:
        """The episode summary (:meth:`Episode.summary`) recorded with the trace."""
        return json.loads(self.metadata["summary"])

    @property
    def terminal(self) -> np.ndarray | None:
        """The (len(AIRCRAFT_COLUMNS),) state after the last frame (:attr:`Episode.terminal`), or
        None in a trace that does not record it."""
        raw = self.metadata.get("terminal_state")
        if raw is None:
            return None
        values = json.loads(raw)
        if not isinstance(values, list) or len(values) != len(AIRCRAFT_COLUMNS):
            raise TraceError(f"{self.path}: terminal_state is not {len(AIRCRAFT_COLUMNS)} numbers")
        return np.array(values, dtype=np.float64)

    @property
    def toolkit_version(self) -> str:
        return self.metadata.get("toolkit_version", "")

    @property
    def jsbsim_version(self) -> str:
        return self.metadata.get("jsbsim_version", "")

    def episode(self) -> Episode:
        """The recorded episode as an :class:`Episode` (data, events, oracles, end, touchdown, bounces).

        Raises:
            TraceError: the trace's columns are not this toolkit's :data:`COLUMNS`.
        """
        if self.columns != COLUMNS:
            raise TraceError(f"{self.path}: its columns differ from this toolkit's: it cannot be an Episode")
        oracles: dict[str, Event | None] = dict.fromkeys(ORACLES)
        for ev in self.events:
            if ev.kind in oracles and oracles[ev.kind] is None:
                oracles[ev.kind] = ev
        summary = self.summary
        return Episode(
            seed=self.seed,
            data=self.data.copy(),
            events=list(self.events),
            oracles=oracles,
            end_reason=summary["end_reason"],
            touchdown=summary["touchdown"],
            bounces=int(summary["bounces"]),
            terminal=self.terminal,
            trim_elevator_deg=self.trim_elevator_deg,
            signals={k: v.copy() for k, v in self.signals.items()},
        )


def data_sha256(data: np.ndarray) -> str:
    """The hex SHA-256 of a data array's raw little-endian float64 bytes, row-major (the metadata's
    ``data_sha256``)."""
    return hashlib.sha256(memoryview(np.ascontiguousarray(data, dtype="<f8")).cast("B")).hexdigest()


def to_json(value: Any) -> str:
    """``value`` as JSON text, numpy values included (:func:`~ast_toolkit.fileio.json_default`)."""
    return json.dumps(value, default=json_default)


def event_text(ev: Event) -> str:
    """One line for a viewer's log: ``kind: key = value, ...`` (floats to 4 significant digits)."""
    parts = []
    for key, value in ev.evidence.items():
        shown = f"{value:.4g}" if isinstance(value, float) else to_json(value)
        parts.append(f"{key} = {shown}")
    return f"{ev.kind}" + (f": {', '.join(parts)}" if parts else "")


def policy_spec(policy: Policy | Mapping[str, Any]) -> dict[str, Any]:
    """The policy's spec as plain JSON data, ``{"kind": str, "params": {...}}``.

    Args:
        policy: a policy, or its spec.

    Raises:
        ValueError: ``policy`` is neither a policy nor a spec.
    """
    spec = policy.spec() if isinstance(policy, Policy) else policy
    if not isinstance(spec, Mapping) or not isinstance(spec.get("kind"), str) or not isinstance(
        spec.get("params", {}), Mapping
    ):
        raise ValueError(f'policy must be a Policy or a spec {{"kind": str, "params": {{...}}}}, got {spec!r}')
    return json.loads(to_json(dict(spec)))


def episode_data(episode: Episode, seed: int) -> np.ndarray:
    """The episode's (T, len(COLUMNS)) float64 data array, checked for a trace.

    Args:
        episode: the episode to record.
        seed: the seed it was flown with.

    Raises:
        ValueError: ``seed`` is not the episode's, the data is not (T, len(COLUMNS)), or a time is
            not finite (the times are the messages' log times).
    """
    if seed != episode.seed:
        raise ValueError(f"seed {seed} is not the episode's seed {episode.seed}")
    data = np.asarray(episode.data, dtype=np.float64)
    if data.ndim != 2 or data.shape[1] != len(COLUMNS):
        raise ValueError(f"episode data must be (T, {len(COLUMNS)}), got {data.shape}")
    if not np.isfinite(data[:, COLUMN_INDEX["t_s"]]).all():
        raise ValueError("episode times t_s must be finite (they are the messages' log times)")
    return data


def metadata_record(
    episode: Episode, data: np.ndarray, scenario: Scenario, spec: Mapping[str, Any], *, seed: int, attacker: str,
) -> dict[str, str]:
    """The ``ast_toolkit.trace`` metadata record of an episode (every value a string).

    Args:
        episode: the episode recorded.
        data: its data array, as :func:`episode_data` returned it.
        scenario: the scenario it was flown in.
        spec: the policy spec that flew it (:func:`policy_spec`).
        seed: the episode seed.
        attacker: the name of the attacker that proposed the policy (may be empty).
    """
    import jsbsim  # only its version, here: reading traces does not load the simulator

    metadata = {
        "format": FORMAT,
        "format_version": str(FORMAT_VERSION),
        "seed": str(int(seed)),
        "attacker": attacker,
        "toolkit_version": ast_toolkit.__version__,
        "jsbsim_version": jsbsim.__version__,
        "scenario_name": scenario.name,
        "lanes": to_json({name: law.identity.to_dict() for name, law in lane_laws(scenario).items()}),
        "policy_kind": spec["kind"],
        "frames": str(data.shape[0]),
        "columns": to_json(list(COLUMNS)),
        "data_sha256": data_sha256(data),
        "end_reason": episode.end_reason,
        "failures": ",".join(episode.failures),
        "max_d_deg": repr(episode.max_d_deg),
        "summary": to_json(episode.summary()),
    }
    if episode.terminal is not None:  # the state after the last frame (AIRCRAFT_COLUMNS), for requirements
        metadata["terminal_state"] = to_json([float(v) for v in episode.terminal])
    if episode.trim_elevator_deg is not None:  # where the lanes started: the attribution replays from it
        metadata["trim_elevator_deg"] = repr(float(episode.trim_elevator_deg))
    return metadata


def extra_record(extra: Mapping[str, Any] | None) -> dict[str, str]:
    """The ``ast_toolkit.extra`` metadata record: keys as strings, non-string values as JSON."""
    return {str(k): v if isinstance(v, str) else to_json(v) for k, v in (extra or {}).items()}
