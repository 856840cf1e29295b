"""Write a trace: :func:`write_trace`, one self-contained MCAP file per episode, atomically.

What the file holds is :mod:`ast_toolkit.traces.record`'s docstring. Writing costs mostly the MCAP
writer's per-message work (one message per frame) and setting the fields that changed since the
previous frame on one reused ``Frame`` (:func:`_frame_payloads`); the measured size and time are
the reference data ``reports/benchmarks/traces/``, which ``ast-toolkit bench trace`` recreates.
Writing is atomic (a temporary file in the same directory, fsync, :func:`os.replace`), so a failed
or interrupted write never leaves a partial trace at the final path.
"""

from __future__ import annotations

import bisect
import json
from collections.abc import Mapping
from functools import partial
from operator import call
from pathlib import Path
from typing import IO, Any

import numpy as np
from foxglove_schemas_protobuf.Log_pb2 import Log
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType
from mcap.writer import Writer as McapWriter
from mcap_protobuf.schema import build_file_descriptor_set

import ast_toolkit
from ast_toolkit.contract import COLUMN_INDEX, ORACLES, REQUIREMENT_EVENT, Episode, Event
from ast_toolkit.fileio import atomic_file
from ast_toolkit.lanes import fmu_payload
from ast_toolkit.policies import Policy
from ast_toolkit.scenario import Scenario
from ast_toolkit.traces.record import (
    CHANNEL_COLUMNS_KEY,
    EXTRA_METADATA_NAME,
    FMU_ATTACHMENT_PREFIX,
    METADATA_NAME,
    POLICY_ATTACHMENT,
    SCENARIO_ATTACHMENT,
    episode_data,
    event_text,
    extra_record,
    metadata_record,
    policy_spec,
    to_json,
)
from ast_toolkit.traces.schema import (
    EVENTS_TOPIC,
    FRAME_COLUMNS,
    FRAME_GROUPS,
    FRAME_TOPIC,
    LOG_TOPIC,
    SIGNAL_NAMES_KEY,
    SIGNALS_TOPIC,
    EventMessage,
    FrameMessage,
    signals_message,
)

_LOG_LEVELS = {"sim_fault": Log.ERROR, REQUIREMENT_EVENT: Log.WARNING,
               **{name: Log.WARNING for name in ORACLES if name != "sim_fault"}}


def _ns(t_s: float) -> int:
    """Simulated time in s -> MCAP time in ns (simulated, from the episode start)."""
    return max(0, round(t_s * 1e9))


def _frame_payloads(data: np.ndarray) -> list[bytes]:
    """Every frame's serialised ``Frame`` message, in frame order.

    One ``Frame`` is reused: for each frame, only the fields whose value differs from the previous
    frame's, bit for bit, are set (about two thirds of them in a landing; the first frame's are
    compared with +0.0, a new message's value), then it is serialised. Since proto3 writes every
    double whose bits are not those of +0.0 and nothing else, the bytes are those of a ``Frame``
    built anew from the row (the tests check it), for a fraction of the cost: a field set is far
    cheaper than building a message. The whole episode is one C-level ``map`` over (setter, value)
    steps, frame by frame, each frame's steps ending with one that serialises: numpy finds the
    fields that change and gathers their setters and values.
    """
    out: list[bytes] = []
    frame = FrameMessage()
    serialise, append = frame.SerializeToString, out.append
    steps = np.empty(len(FRAME_COLUMNS) + 1, dtype=object)  # per column of FRAME_COLUMNS, then one more
    j = 0
    for group in FRAME_GROUPS:  # FRAME_COLUMNS: group by group
        sub = getattr(frame, group.field)
        sub.SetInParent()  # every group present in every frame, even with all its fields +0.0
        for name in group.fields:
            steps[j] = partial(setattr, sub, name)  # value -> sub.name = value
            j += 1
    steps[j] = lambda _: append(serialise())  # the extra last column: the frame's message, done
    values = np.zeros((data.shape[0], j + 1))
    values[:, :j] = data[:, [COLUMN_INDEX[c] for c in FRAME_COLUMNS]]
    bits = values.view(np.uint64)
    changed = np.empty(bits.shape, dtype=bool)
    changed[:1] = bits[:1] != 0
    changed[1:] = bits[1:] != bits[:-1]
    changed[:, j] = True
    rows, cols = np.nonzero(changed)  # row-major: frame by frame, each frame's serialisation last
    any(map(call, steps[cols].tolist(), values[rows, cols].tolist()))  # each returns None: all run
    return out


def _signal_payloads(signals: Mapping[str, np.ndarray], frames: int) -> tuple[type, dict[str, list[str]], list[bytes]] | None:
    """The lanes' exposed signals as one message a frame (:func:`~ast_toolkit.traces.schema.signals_message`),
    serialised as :func:`_frame_payloads` does: (message class, each lane's names, payloads), or None
    without signals."""
    names: dict[str, list[str]] = {"com": [], "mon": []}
    for key in signals:
        lane, _, name = key.partition(".")
        names[lane].append(name)
    if not signals:
        return None
    cls, fields = signals_message(tuple(names["com"]), tuple(names["mon"]))
    message = cls()
    payloads: list[bytes] = []
    serialise, append = message.SerializeToString, payloads.append
    setters, columns = [], []
    for lane, lane_fields in fields.items():
        sub = getattr(message, lane)
        sub.SetInParent()
        for field, name in zip(lane_fields, names[lane], strict=True):
            setters.append(partial(setattr, sub, field))
            column = signals[f"{lane}.{name}"]
            if column.shape != (frames,):
                raise ValueError(f"the {lane} signal {name!r} has shape {column.shape}, the data {frames} frames")
            columns.append(column)
    steps = np.empty(len(setters) + 1, dtype=object)
    steps[: len(setters)] = setters
    steps[len(setters)] = lambda _: append(serialise())
    values = np.zeros((frames, len(setters) + 1))
    values[:, : len(setters)] = np.stack(columns, axis=1)
    bits = values.view(np.uint64)
    changed = np.empty(bits.shape, dtype=bool)
    changed[:1] = bits[:1] != 0
    changed[1:] = bits[1:] != bits[:-1]
    changed[:, len(setters)] = True
    rows, cols = np.nonzero(changed)
    any(map(call, steps[cols].tolist(), values[rows, cols].tolist()))
    return cls, names, payloads


def _write_mcap(
    out: IO[bytes], data: np.ndarray, events: list[Event], scenario_toml: str, policy_json: str,
    metadata: dict[str, str], extra: dict[str, str], fmus: Mapping[str, bytes] | None = None,
    signals: Mapping[str, np.ndarray] | None = None,
) -> None:
    # zstd chunks (this writer runs it at level 3, no option): LZ4 hardly compresses these
    # messages, their doubles' low bits being noise (reports/benchmarks/traces/ has the sizes and
    # times); Foxglove and Rerun read both. The writer's default 1 MiB chunks: bigger ones are
    # no smaller and no faster. The data-section CRC (checked on reading) costs little of the write.
    writer = McapWriter(out, compression=CompressionType.ZSTD, enable_crcs=True, enable_data_crcs=True)
    writer.start(profile="", library=f"ast_toolkit {ast_toolkit.__version__}; {LIBRARY_IDENTIFIER}")
    writer.add_metadata(METADATA_NAME, metadata)
    if extra:
        writer.add_metadata(EXTRA_METADATA_NAME, extra)
    writer.add_attachment(0, 0, SCENARIO_ATTACHMENT, "application/toml", scenario_toml.encode("utf-8"))
    writer.add_attachment(0, 0, POLICY_ATTACHMENT, "application/json", policy_json.encode("utf-8"))
    for digest, fmu in sorted((fmus or {}).items()):
        writer.add_attachment(0, 0, f"{FMU_ATTACHMENT_PREFIX}{digest}.fmu", "application/zip", fmu)

    def channel(topic: str, cls: type, columns: tuple[str, ...] = ()) -> int:
        fds = build_file_descriptor_set(cls).SerializeToString()
        schema_id = writer.register_schema(cls.DESCRIPTOR.full_name, SchemaEncoding.Protobuf, fds)
        meta = {CHANNEL_COLUMNS_KEY: ",".join(columns)} if columns else {}
        return writer.register_channel(topic, MessageEncoding.Protobuf, schema_id, meta)

    frame_id = channel(FRAME_TOPIC, FrameMessage, FRAME_COLUMNS)
    events_id = channel(EVENTS_TOPIC, EventMessage)
    log_id = channel(LOG_TOPIC, Log)
    lane_signals = _signal_payloads(signals or {}, data.shape[0])
    if lane_signals is not None:
        cls, names, signal_payloads = lane_signals
        fds = build_file_descriptor_set(cls).SerializeToString()
        schema_id = writer.register_schema(cls.DESCRIPTOR.full_name, SchemaEncoding.Protobuf, fds)
        signals_id = writer.register_channel(SIGNALS_TOPIC, MessageEncoding.Protobuf, schema_id,
                                             {SIGNAL_NAMES_KEY: json.dumps(names)})

    add = writer.add_message
    payloads = _frame_payloads(data)
    t_ns = np.maximum(np.rint(data[:, COLUMN_INDEX["t_s"]] * 1e9), 0).astype(np.int64).tolist()  # _ns, per frame
    written = 0

    def write_frames(stop: int) -> None:  # frames written .. stop - 1
        nonlocal written
        for k in range(written, stop):
            add(frame_id, t_ns[k], payloads[k], t_ns[k], k)
            if lane_signals is not None:
                add(signals_id, t_ns[k], signal_payloads[k], t_ns[k], k)
        written = max(written, stop)

    for ev in events:  # each before the first frame at or after it, as the log times go
        ns = _ns(ev.time_s)
        write_frames(bisect.bisect_left(t_ns, ns))
        msg = EventMessage(time_s=ev.time_s, kind=ev.kind, evidence_json=to_json(ev.evidence))
        add(events_id, ns, msg.SerializeToString(), ns)
        log = Log(level=_LOG_LEVELS.get(ev.kind, Log.INFO), message=event_text(ev), name="ast_toolkit")
        log.timestamp.FromNanoseconds(ns)
        add(log_id, ns, log.SerializeToString(), ns)
    write_frames(len(t_ns))
    writer.finish()


def write_trace(
    path: str | Path,
    episode: Episode,
    scenario: Scenario,
    policy: Policy | Mapping[str, Any],
    *,
    seed: int,
    attacker: str = "",
    extra_metadata: Mapping[str, Any] | None = None,
) -> Path:
    """Save one episode as a self-contained MCAP trace, atomically.

    Args:
        path: the trace file to write (its folder is created if needed; an existing file is
            replaced only once the new one is complete).
        episode: the episode, as :func:`~ast_toolkit.sim.core.rollout` returned it.
        scenario: the scenario it was flown in.
        policy: the policy that flew it, or its spec (``{"kind", "params"}``).
        seed: the episode seed it was flown with (must be ``episode.seed``).
        attacker: the name of the attacker that proposed the policy (may be empty).
        extra_metadata: more key -> value metadata (non-string values are stored as JSON).

    Returns:
        The path written.

    Raises:
        ValueError: ``seed`` is not the episode's, the data is not (T, len(COLUMNS)), a time is
            not finite, or the policy is not a policy or a spec.
    """
    path = Path(path)
    data = episode_data(episode, seed)
    spec = policy_spec(policy)
    metadata = metadata_record(episode, data, scenario, spec, seed=seed, attacker=attacker)
    extra = extra_record(extra_metadata)
    with atomic_file(path, sync_dir=True) as out:
        _write_mcap(out, data, episode.events, scenario.to_toml(), to_json(spec), metadata, extra,
                    fmu_payload(scenario), episode.signals)
    return path

