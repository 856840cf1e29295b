"""Decode a trace: :func:`read_trace`, for the three trace formats.

The container is checked first (:func:`~ast_toolkit.traces.container.read_records`); then the
metadata record, the attachments, the per-frame channels and the events are decoded, and checked
against each other: each frame's message carries its frame's time, and the array the messages give
is the one written, its digest (format 3) or the data attachment bit for bit (formats 1 and 2).
What a viewer shows is what :mod:`ast_toolkit.sim.replay` checks.

The formats (:data:`~ast_toolkit.traces.record.FORMAT_VERSION`):

* 3: one ``/frame`` channel of nested ``Frame`` messages, which are the data (``data_sha256`` in
  the metadata), zstd chunks;
* 2: the same channel, LZ4 chunks, and the data array again as the raw attachment
  ``episode_data.f64le``;
* 1: five per-frame channels of flat messages, and that attachment.

Any channel with the ``ast_toolkit.columns`` metadata is taken apart by its schema
(:func:`_frames_from_channels`), so one decoder reads the three. A format newer than this
toolkit's is refused, naming the upgrade.
"""

from __future__ import annotations

import json
import tomllib
from operator import attrgetter
from pathlib import Path

import numpy as np
from google.protobuf.descriptor import Descriptor, FieldDescriptor
from google.protobuf.message import DecodeError
from mcap.exceptions import McapError
from mcap.records import Channel
from mcap.well_known import MessageEncoding
from mcap_protobuf.decoder import DecoderFactory

from ast_toolkit.contract import Event
from ast_toolkit.lanelaw import LawError
from ast_toolkit.lanes import provide_fmu
from ast_toolkit.scenario import ScenarioError, scenario_from_dict
from ast_toolkit.traces.container import Records, read_records, trace_metadata
from ast_toolkit.traces.record import (
    CHANNEL_COLUMNS_KEY,
    DATA_ATTACHMENT,
    EXTRA_METADATA_NAME,
    FMU_ATTACHMENT_PREFIX,
    FORMAT_VERSION,
    METADATA_NAME,
    POLICY_ATTACHMENT,
    SCENARIO_ATTACHMENT,
    Trace,
    TraceError,
    data_sha256,
)
from ast_toolkit.traces.schema import EVENTS_TOPIC, SIGNAL_NAMES_KEY, SIGNALS_TOPIC, EventMessage


def _decoder(path: Path, rec: Records, channel: Channel, expected: str):
    schema = rec.schemas.get(channel.schema_id)
    if schema is None or schema.name != expected or channel.message_encoding != MessageEncoding.Protobuf:
        got = f"{channel.message_encoding} {schema.name if schema else '(no schema)'}"
        raise TraceError(f"{path}: channel {channel.topic} is {got}, expected protobuf {expected}")
    try:
        return DecoderFactory().decoder_for(channel.message_encoding, schema)
    except (McapError, DecodeError, TypeError, KeyError, ValueError) as err:
        raise TraceError(f"{path}: channel {channel.topic}: unreadable protobuf schema ({err})") from None


def _leaves(path: Path, topic: str, descriptor: Descriptor, prefix: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    """The paths of a per-frame message's ``double`` fields, depth first, in field-number order."""
    out: list[tuple[str, ...]] = []
    for f in sorted(descriptor.fields, key=lambda f: f.number):
        repeated = f.is_repeated if hasattr(f, "is_repeated") else f.label == FieldDescriptor.LABEL_REPEATED
        if repeated:  # (protobuf 7 has only is_repeated, 5.29 only label)
            raise TraceError(f"{path}: channel {topic}: repeated field {'.'.join((*prefix, f.name))}")
        if f.type == FieldDescriptor.TYPE_MESSAGE:
            out += _leaves(path, topic, f.message_type, (*prefix, f.name))
        elif f.type == FieldDescriptor.TYPE_DOUBLE:
            out.append((*prefix, f.name))
        else:
            raise TraceError(f"{path}: channel {topic}: field {'.'.join((*prefix, f.name))} is not a double")
    return out


def _frames_from_channels(path: Path, rec: Records, columns: tuple[str, ...], frames: int) -> np.ndarray:
    """The data array rebuilt from the per-frame channels, (frames, len(columns)).

    A per-frame channel is one with the :data:`CHANNEL_COLUMNS_KEY` metadata: its message's
    ``double`` leaves (nested messages taken apart, :func:`_leaves`) hold those columns, in order.
    Each channel must have one message per frame (its ``sequence``), logged at the frame's time.
    """
    out = np.full((frames, len(columns)), np.nan)
    seen: set[str] = set()
    stamped: list[tuple[Channel, np.ndarray, np.ndarray]] = []  # channel, sequences, log times
    index = {c: i for i, c in enumerate(columns)}
    for channel in rec.channels.values():
        carried = channel.metadata.get(CHANNEL_COLUMNS_KEY)
        if not carried:
            continue
        cols = tuple(carried.split(","))
        unknown = [c for c in cols if c not in index]
        if unknown or seen.intersection(cols) or len(set(cols)) != len(cols):
            raise TraceError(f"{path}: channel {channel.topic} carries unknown or repeated columns {cols}")
        seen.update(cols)
        schema = rec.schemas.get(channel.schema_id)
        decode = _decoder(path, rec, channel, schema.name if schema else "a per-frame message")
        leaves = _leaves(path, channel.topic, decode(b"").DESCRIPTOR)
        if len(leaves) != len(cols):
            raise TraceError(f"{path}: channel {channel.topic}: {len(leaves)} fields for {len(cols)} columns")
        get = attrgetter(*(".".join(leaf) for leaf in leaves))  # every leaf (a tuple, if more than one)
        msgs = rec.messages.get(channel.id, [])
        sequence = [m.sequence for m in msgs]
        if len(msgs) != frames or sorted(sequence) != list(range(frames)):
            raise TraceError(f"{path}: channel {channel.topic} has {len(msgs)} messages, not one per frame ({frames})")
        try:
            rows = [get(decode(m.data)) for m in msgs]
        except DecodeError as err:
            raise TraceError(f"{path}: channel {channel.topic}: undecodable message ({err})") from None
        if frames:
            values = np.array(rows, dtype=np.float64).reshape(frames, len(cols))
            out[np.array(sequence)[:, None], [index[c] for c in cols]] = values
            stamped.append((channel, np.array(sequence), np.array([m.log_time for m in msgs], dtype=np.uint64)))
    missing = [c for c in columns if c not in seen]
    if missing:
        raise TraceError(f"{path}: no channel carries the columns {', '.join(missing)}")
    if "t_s" in index:  # each frame's message is logged at its frame's time, as the writer does
        t_s = out[:, index["t_s"]]
        ok = np.isfinite(t_s) & (t_s < 1e9)
        t_ns = np.where(ok, np.maximum(np.rint(np.where(ok, t_s, 0.0) * 1e9), 0), 0).astype(np.uint64)
        for channel, sequence, log_time in stamped:
            wrong = np.flatnonzero(~ok[sequence] | (log_time != t_ns[sequence]))
            if wrong.size:
                k = int(sequence[wrong[0]])
                raise TraceError(f"{path}: inconsistent trace: on {channel.topic}, frame {k}'s message is logged at "
                                 f"{int(log_time[wrong[0]])} ns, and its t_s is {float(t_s[k])!r} s")
    return out


def _events(path: Path, rec: Records) -> list[Event]:
    channels = [c for c in rec.channels.values() if c.topic == EVENTS_TOPIC]
    if len(channels) != 1:
        raise TraceError(f"{path}: expected one {EVENTS_TOPIC} channel, found {len(channels)}")
    decode = _decoder(path, rec, channels[0], EventMessage.DESCRIPTOR.full_name)
    events = []
    try:
        for m in rec.messages.get(channels[0].id, []):
            msg = decode(m.data)
            evidence = json.loads(msg.evidence_json) if msg.evidence_json else {}
            if not isinstance(evidence, dict):
                raise ValueError("evidence is not a JSON object")
            events.append(Event(msg.time_s, msg.kind, evidence))
    except (DecodeError, ValueError) as err:
        raise TraceError(f"{path}: {EVENTS_TOPIC}: unreadable event ({err})") from None
    return events


def _signals(path: Path, rec: Records, frames: int) -> dict[str, np.ndarray]:
    """The lanes' exposed signals from the ``/fcc/signals`` channel (none in an older trace)."""
    channels = [c for c in rec.channels.values() if c.topic == SIGNALS_TOPIC]
    if not channels:
        return {}
    channel = channels[0]
    msgs = rec.messages.get(channel.id, [])
    if len(channels) > 1 or len(msgs) != frames or sorted(m.sequence for m in msgs) != list(range(frames)):
        raise TraceError(f"{path}: channel {SIGNALS_TOPIC} has {len(msgs)} messages, not one per frame ({frames}), "
                         "or is repeated")
    try:
        names = json.loads(channel.metadata.get(SIGNAL_NAMES_KEY, ""))
        if not (isinstance(names, dict) and set(names) <= {"com", "mon"}
                and all(isinstance(v, list) and all(isinstance(n, str) for n in v) for v in names.values())):
            raise ValueError('not {"com": [names], "mon": [names]}')
    except ValueError as err:
        raise TraceError(f"{path}: channel {SIGNALS_TOPIC}: bad {SIGNAL_NAMES_KEY!r} metadata ({err})") from None
    keys = [f"{lane}.{n}" for lane in ("com", "mon") for n in names.get(lane, [])]
    schema = rec.schemas.get(channel.schema_id)
    decode = _decoder(path, rec, channel, schema.name if schema else "a signals message")
    leaves = _leaves(path, SIGNALS_TOPIC, decode(b"").DESCRIPTOR)
    if len(leaves) != len(keys) or not keys:
        raise TraceError(f"{path}: channel {SIGNALS_TOPIC}: {len(leaves)} fields for {len(keys)} signals")
    get = attrgetter(*(".".join(leaf) for leaf in leaves))
    try:
        rows = [get(decode(m.data)) for m in msgs]
    except DecodeError as err:
        raise TraceError(f"{path}: channel {SIGNALS_TOPIC}: undecodable message ({err})") from None
    values = np.zeros((frames, len(keys)))
    if frames:
        values[[m.sequence for m in msgs]] = np.array(rows, dtype=np.float64).reshape(frames, len(keys))
    return {k: values[:, i].copy() for i, k in enumerate(keys)}


def _text_attachment(path: Path, rec: Records, name: str) -> str:
    att = rec.attachments.get(name)
    if att is None:
        raise TraceError(f"{path}: no {name!r} attachment")
    try:
        return bytes(att.data).decode("utf-8")
    except UnicodeDecodeError:
        raise TraceError(f"{path}: attachment {name!r} is not UTF-8 text") from None


def _check_data_attachment(path: Path, rec: Records, columns: tuple[str, ...], data: np.ndarray) -> None:
    """Formats 1 and 2: the raw data attachment must hold the channels' data bit for bit."""
    raw = rec.attachments.get(DATA_ATTACHMENT)
    if raw is None:
        raise TraceError(f"{path}: no {DATA_ATTACHMENT!r} attachment")
    frames = data.shape[0]
    if len(raw.data) != frames * len(columns) * 8:
        raise TraceError(
            f"{path}: attachment {DATA_ATTACHMENT!r} holds {len(raw.data)} bytes, not {frames} x {len(columns)} float64"
        )
    attached = np.frombuffer(bytes(raw.data), dtype="<f8").reshape(frames, len(columns))
    differ = attached.view(np.uint64) != data.view(np.uint64)
    if differ.any():
        k, c = (int(i) for i in np.argwhere(differ)[0])
        raise TraceError(
            f"{path}: inconsistent trace: at frame {k}, column {columns[c]} the channels hold "
            f"{float(data[k, c])!r} and the data attachment {float(attached[k, c])!r}"
        )


def read_trace(path: str | Path) -> Trace:
    """Read a trace written by :func:`~ast_toolkit.traces.write.write_trace`, of any format up to this one.

    Every checksum is checked, the file must end at its footer, every frame's message must carry its
    frame's time, and the data the per-frame channels give must be the array written: its digest
    (format 3), or the data attachment bit for bit (formats 1 and 2).

    Args:
        path: the trace file.

    Raises:
        TraceError: the file is missing, not MCAP, truncated, corrupt, not an ast_toolkit trace, of
            a newer format, or inconsistent; the message names the file and what is wrong.
    """
    path = Path(path)
    rec = read_records(path)
    meta = trace_metadata(path, rec.metadata)
    try:
        version = int(meta.get("format_version", ""))
        seed = int(meta["seed"])
        columns = tuple(json.loads(meta["columns"]))
        frames = int(meta["frames"])
        json.loads(meta["summary"])
    except (KeyError, ValueError, TypeError) as err:
        raise TraceError(f"{path}: bad {METADATA_NAME!r} metadata ({type(err).__name__}: {err})") from None
    if version < 1:
        raise TraceError(f"{path}: bad {METADATA_NAME!r} metadata (format_version {version})")
    if version > FORMAT_VERSION:
        raise TraceError(
            f"{path}: trace format {version} is newer than this toolkit reads ({FORMAT_VERSION}): upgrade ast_toolkit"
        )
    if not all(isinstance(c, str) for c in columns) or len(set(columns)) != len(columns) or frames < 0:
        raise TraceError(f"{path}: bad {METADATA_NAME!r} metadata (columns or frames)")

    for name, att in rec.attachments.items():  # the lanes' FMUs, before the scenario that names them
        if name.startswith(FMU_ATTACHMENT_PREFIX):
            digest = name[len(FMU_ATTACHMENT_PREFIX):].removesuffix(".fmu")
            try:
                provide_fmu(bytes(att.data), digest)
            except LawError as err:
                raise TraceError(f"{path}: attachment {name!r}: {err}") from None
    toml_text = _text_attachment(path, rec, SCENARIO_ATTACHMENT)
    try:
        scenario = scenario_from_dict(tomllib.loads(toml_text), f"{path} (attachment {SCENARIO_ATTACHMENT})")
    except tomllib.TOMLDecodeError as err:
        raise TraceError(f"{path}: attachment {SCENARIO_ATTACHMENT!r} is not valid TOML ({err})") from None
    except ScenarioError as err:
        raise TraceError(str(err)) from None
    try:
        spec = json.loads(_text_attachment(path, rec, POLICY_ATTACHMENT))
    except ValueError as err:
        raise TraceError(f"{path}: attachment {POLICY_ATTACHMENT!r} is not valid JSON ({err})") from None
    if not isinstance(spec, dict) or not isinstance(spec.get("kind"), str):
        raise TraceError(f'{path}: attachment {POLICY_ATTACHMENT!r} is not a policy spec {{"kind", "params"}}')

    data = _frames_from_channels(path, rec, columns, frames)
    if version >= 3:
        digest = data_sha256(data)
        if meta.get("data_sha256") != digest:
            raise TraceError(
                f"{path}: inconsistent trace: the data its /frame messages hold is not the data written "
                f"(SHA-256 {digest}, recorded {meta.get('data_sha256', '(none)')})"
            )
    else:
        _check_data_attachment(path, rec, columns, data)

    return Trace(
        path=path,
        seed=seed,
        attacker=meta.get("attacker", ""),
        scenario=scenario,
        scenario_toml=toml_text,
        policy_spec=spec,
        columns=columns,
        data=data,
        events=_events(path, rec),
        metadata=meta,
        extra_metadata=rec.metadata.get(EXTRA_METADATA_NAME, {}),
        signals=_signals(path, rec, frames),
    )
