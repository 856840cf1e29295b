"""Write and read traces: one self-contained MCAP file per saved episode.

A trace holds everything needed to look at an episode and to fly it again:

* one per-frame channel, ``/frame``: a protobuf ``Frame`` message per frame
  (:mod:`ast_toolkit.traces.schema`) whose submessages hold every column, ``log_time`` =
  ``publish_time`` = the frame's simulated time in ns, ``sequence`` = the frame index; the events on
  ``/events`` (lossless) and ``/log`` (``foxglove.Log``, for viewers);
* attachments: ``scenario.toml`` (the resolved scenario, :meth:`Scenario.to_toml`) and
  ``policy.json`` (the policy spec, :meth:`Policy.spec`);
* metadata record ``ast_toolkit.trace``: format and version, seed, attacker, toolkit and JSBSim
  versions, the columns, the SHA-256 of the data array (``data_sha256``: its raw little-endian
  float64 bytes, row-major, columns as listed) and the episode summary as JSON;
  ``ast_toolkit.extra`` holds the caller's extra metadata.

The ``/frame`` messages are the data: read back, they give ``Episode.data`` bit for bit, which the
digest, taken from the episode's array when writing, checks on reading. Format 2 also held the
whole array as a raw attachment, ``episode_data.f64le``, which duplicated the messages and was
about 60 % of the file; format 3 drops it and compresses its chunks with zstd rather than LZ4
(LZ4 hardly compresses these messages, their doubles' low bytes being noise): a landing's trace
is 2.3 to 2.8x smaller.

Writing costs mostly the MCAP writer's per-message work (one message per frame) and setting the
fields that changed since the previous frame on one reused ``Frame`` (:func:`_frame_payloads`).
Writing is atomic (a temporary file in the same directory, fsync, :func:`os.replace`), so a failed
or interrupted write never leaves a partial trace at the final path. Reading checks every checksum
(the summary's too), that the file ends at its footer, that it is one of ours, that each frame's
message carries its frame's time, and that the array the messages give is the one written (its
digest; in format 2, the data attachment bit for bit): what a viewer shows is what
:mod:`ast_toolkit.sim.replay` checks. Traces of formats 2 and 1 (five per-frame channels of flat
messages) read and replay as well: any channel with the ``ast_toolkit.columns`` metadata is taken
apart by its schema. Nothing read from a file is ever unpickled or evaluated.
"""

from __future__ import annotations

import bisect
import contextlib
import hashlib
import json
import os
import struct
import tomllib
import zlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import partial
from operator import attrgetter, call
from pathlib import Path
from typing import IO, Any, BinaryIO

import numpy as np
import zstandard
from foxglove_schemas_protobuf.Log_pb2 import Log
from google.protobuf.descriptor import Descriptor, FieldDescriptor
from google.protobuf.message import DecodeError
from mcap.exceptions import EndOfFile, InvalidMagic, McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Attachment, Channel, DataEnd, Footer, Message, Metadata, Schema
from mcap.stream_reader import CRCValidationError, StreamReader
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType
from mcap.writer import Writer as McapWriter
from mcap_protobuf.decoder import DecoderFactory
from mcap_protobuf.schema import build_file_descriptor_set

import ast_toolkit
from ast_toolkit.contract import (
    AIRCRAFT_COLUMNS,
    COLUMN_INDEX,
    COLUMNS,
    ORACLES,
    REQUIREMENT_EVENT,
    Episode,
    Event,
)
from ast_toolkit.fileio import atomic_file, json_default
from ast_toolkit.policies import Policy
from ast_toolkit.scenario import Scenario, ScenarioError, scenario_from_dict
from ast_toolkit.traces.schema import (
    EVENTS_TOPIC,
    FRAME_COLUMNS,
    FRAME_GROUPS,
    FRAME_TOPIC,
    LOG_TOPIC,
    EventMessage,
    FrameMessage,
)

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
#: Channel metadata key: the episode columns a per-frame channel carries, comma-separated, in the
#: order of its message's leaf fields (depth first, in field-number order).
CHANNEL_COLUMNS_KEY = "ast_toolkit.columns"

_MAX_RECORD_BYTES = 1 << 30
_MAGIC = b"\x89MCAP0\r\n"
#: The footer record: opcode (1 byte), length (8), summary_start and summary_offset_start (8 each),
#: summary_crc (4).
_FOOTER_BYTES = 1 + 8 + 8 + 8 + 4
_LOG_LEVELS = {"sim_fault": Log.ERROR, REQUIREMENT_EVENT: Log.WARNING,
               **{name: Log.WARNING for name in ORACLES if name != "sim_fault"}}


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
        None in a trace written before it was recorded."""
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
        )


# -- writing ----------------------------------------------------------------------------------


def data_sha256(data: np.ndarray) -> str:
    """The hex SHA-256 of a data array's raw little-endian float64 bytes, row-major (the metadata's
    ``data_sha256``)."""
    return hashlib.sha256(memoryview(np.ascontiguousarray(data, dtype="<f8")).cast("B")).hexdigest()


def _to_json(value: Any) -> str:
    return json.dumps(value, default=json_default)


def _ns(t_s: float) -> int:
    """Simulated time in s -> MCAP time in ns (simulated, from the episode start)."""
    return max(0, round(t_s * 1e9))


def event_text(ev: Event) -> str:
    """One line for a viewer's log: ``kind: key = value, ...`` (floats to 4 significant digits)."""
    parts = []
    for key, value in ev.evidence.items():
        shown = f"{value:.4g}" if isinstance(value, float) else _to_json(value)
        parts.append(f"{key} = {shown}")
    return f"{ev.kind}" + (f": {', '.join(parts)}" if parts else "")


def _policy_spec(policy: Policy | Mapping[str, Any]) -> dict[str, Any]:
    spec = policy.spec() if isinstance(policy, Policy) else policy
    if not isinstance(spec, Mapping) or not isinstance(spec.get("kind"), str) or not isinstance(
        spec.get("params", {}), Mapping
    ):
        raise ValueError(f'policy must be a Policy or a spec {{"kind": str, "params": {{...}}}}, got {spec!r}')
    return json.loads(_to_json(dict(spec)))


def _frame_payloads(data: np.ndarray) -> list[bytes]:
    """Every frame's serialised ``Frame`` message, in frame order.

    One ``Frame`` is reused: for each frame, only the fields whose value differs from the previous
    frame's, bit for bit, are set (about two thirds of them in a landing; the first frame's are
    compared with +0.0, a new message's value), then it is serialised. Since proto3 writes every
    double whose bits are not those of +0.0 and nothing else, the bytes are those of a ``Frame``
    built anew from the row (the tests check it), for a fraction of the cost. The whole episode is
    one C-level ``map`` over (setter, value) steps, frame by frame, each frame's steps ending with
    one that serialises: numpy finds the fields that change and gathers their setters and values.
    Measured: a field set costs about 0.1 us; building each frame anew took 2.6x as long as five
    group messages (``cls(**dict(zip(fields, row)))``, format 1) and longer still as one ``Frame``.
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


def _write_mcap(
    out: IO[bytes], data: np.ndarray, events: list[Event], scenario_toml: str, policy_json: str,
    metadata: dict[str, str], extra: dict[str, str],
) -> None:
    # zstd chunks (this writer runs it at level 3, no option): 16 % smaller than LZ4's, which
    # hardly compresses these messages, for a write 1.1-1.3x as long (README, Traces);
    # Foxglove and Rerun read both. The writer's default 1 MiB chunks: bigger ones measured no
    # smaller and no faster. The data-section CRC (checked on reading) costs about 1 % of the write.
    writer = McapWriter(out, compression=CompressionType.ZSTD, enable_crcs=True, enable_data_crcs=True)
    writer.start(profile="", library=f"ast_toolkit {ast_toolkit.__version__}; {LIBRARY_IDENTIFIER}")
    writer.add_metadata(METADATA_NAME, metadata)
    if extra:
        writer.add_metadata(EXTRA_METADATA_NAME, extra)
    writer.add_attachment(0, 0, SCENARIO_ATTACHMENT, "application/toml", scenario_toml.encode("utf-8"))
    writer.add_attachment(0, 0, POLICY_ATTACHMENT, "application/json", policy_json.encode("utf-8"))

    def channel(topic: str, cls: type, columns: tuple[str, ...] = ()) -> int:
        fds = build_file_descriptor_set(cls).SerializeToString()
        schema_id = writer.register_schema(cls.DESCRIPTOR.full_name, SchemaEncoding.Protobuf, fds)
        meta = {CHANNEL_COLUMNS_KEY: ",".join(columns)} if columns else {}
        return writer.register_channel(topic, MessageEncoding.Protobuf, schema_id, meta)

    frame_id = channel(FRAME_TOPIC, FrameMessage, FRAME_COLUMNS)
    events_id = channel(EVENTS_TOPIC, EventMessage)
    log_id = channel(LOG_TOPIC, Log)

    add = writer.add_message
    payloads = _frame_payloads(data)
    t_ns = np.maximum(np.rint(data[:, COLUMN_INDEX["t_s"]] * 1e9), 0).astype(np.int64).tolist()  # _ns, per frame
    written = 0

    def write_frames(stop: int) -> None:  # frames written .. stop - 1
        nonlocal written
        for k in range(written, stop):
            add(frame_id, t_ns[k], payloads[k], t_ns[k], k)
        written = max(written, stop)

    for ev in events:  # each before the first frame at or after it, as the log times go
        ns = _ns(ev.time_s)
        write_frames(bisect.bisect_left(t_ns, ns))
        msg = EventMessage(time_s=ev.time_s, kind=ev.kind, evidence_json=_to_json(ev.evidence))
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
    import jsbsim  # only its version, here: reading traces does not load the simulator

    path = Path(path)
    if seed != episode.seed:
        raise ValueError(f"seed {seed} is not the episode's seed {episode.seed}")
    data = np.asarray(episode.data, dtype=np.float64)
    if data.ndim != 2 or data.shape[1] != len(COLUMNS):
        raise ValueError(f"episode data must be (T, {len(COLUMNS)}), got {data.shape}")
    if not np.isfinite(data[:, COLUMN_INDEX["t_s"]]).all():
        raise ValueError("episode times t_s must be finite (they are the messages' log times)")
    spec = _policy_spec(policy)
    metadata = {
        "format": FORMAT,
        "format_version": str(FORMAT_VERSION),
        "seed": str(int(seed)),
        "attacker": attacker,
        "toolkit_version": ast_toolkit.__version__,
        "jsbsim_version": jsbsim.__version__,
        "scenario_name": scenario.name,
        "policy_kind": spec["kind"],
        "frames": str(data.shape[0]),
        "columns": _to_json(list(COLUMNS)),
        "data_sha256": data_sha256(data),
        "end_reason": episode.end_reason,
        "failures": ",".join(episode.failures),
        "max_d_deg": repr(episode.max_d_deg),
        "summary": _to_json(episode.summary()),
    }
    if episode.terminal is not None:  # the state after the last frame (AIRCRAFT_COLUMNS), for requirements
        metadata["terminal_state"] = _to_json([float(v) for v in episode.terminal])
    extra = {str(k): v if isinstance(v, str) else _to_json(v) for k, v in (extra_metadata or {}).items()}

    with atomic_file(path, sync_dir=True) as out:
        _write_mcap(out, data, episode.events, scenario.to_toml(), _to_json(spec), metadata, extra)
    return path


# -- reading ----------------------------------------------------------------------------------


@dataclass
class _Records:
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: dict[int, list[Message]] = field(default_factory=dict)
    attachments: dict[str, Attachment] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)


@contextlib.contextmanager
def _reading(path: Path, corrupt: str = "corrupt MCAP file"):
    """Turn what reading a bad file raises into one :class:`TraceError` naming the file."""
    try:
        yield
    except TraceError:
        raise
    except FileNotFoundError:
        raise TraceError(f"{path}: trace file not found") from None
    except IsADirectoryError:
        raise TraceError(f"{path}: is a folder, not a trace file") from None
    except InvalidMagic:
        raise TraceError(f"{path}: not an MCAP file (it does not start and end with the MCAP magic bytes)") from None
    except EndOfFile:
        raise TraceError(f"{path}: truncated MCAP file (it ends in the middle, before its footer)") from None
    except CRCValidationError as err:
        raise TraceError(f"{path}: corrupt MCAP file: a checksum does not match ({err})") from None
    except OSError as err:
        raise TraceError(f"{path}: cannot read the file ({err.strerror or err})") from None
    except (McapError, ValueError, struct.error, EOFError, RuntimeError, IndexError, KeyError,
            zstandard.ZstdError) as err:
        raise TraceError(f"{path}: {corrupt} ({type(err).__name__}: {err})") from None


def _check_ending(path: Path, f: BinaryIO, size: int) -> None:
    """The file ends exactly with its footer record and the closing magic, and the summary's
    checksum matches.

    The MCAP reader reads a footer's summary offsets without checking them, and skips the summary
    when reading the file through: a byte changed there would go unnoticed (and mislead a seeking
    reader, a viewer's, about where the chunks are). Per the MCAP specification, the footer's
    ``summary_crc`` is the CRC-32 of every byte from the summary section's start up to, and not
    including, the ``summary_crc`` field itself; 0 means none was computed (every trace writer here
    computes it). A trace always has a summary section (its metadata index, statistics, chunk
    indexes).

    Raises:
        TraceError: the last bytes are not a footer and the magic, the footer points outside the
            file, there is no summary section, or its checksum does not match.
    """
    footer_at = size - len(_MAGIC) - _FOOTER_BYTES
    if footer_at < len(_MAGIC):
        raise TraceError(f"{path}: truncated MCAP file ({size} bytes: shorter than its magic bytes and footer)")
    f.seek(footer_at)
    tail = f.read(_FOOTER_BYTES + len(_MAGIC))
    opcode, length, summary_start, _, summary_crc = struct.unpack("<BQQQI", tail[:_FOOTER_BYTES])
    if tail[_FOOTER_BYTES:] != _MAGIC or opcode != Opcode.FOOTER or length != _FOOTER_BYTES - 9:
        raise TraceError(f"{path}: corrupt MCAP file: it does not end with a footer record and the MCAP magic bytes")
    if summary_start == 0:
        raise TraceError(f"{path}: corrupt MCAP file: its footer points to no summary section (a trace has one)")
    if not len(_MAGIC) < summary_start <= footer_at:
        raise TraceError(f"{path}: corrupt MCAP file: its footer points outside the file (summary at byte "
                         f"{summary_start} of {size})")
    if summary_crc:
        f.seek(summary_start)
        covered = f.read(footer_at + _FOOTER_BYTES - 4 - summary_start)
        crc = zlib.crc32(covered)
        if crc != summary_crc:
            raise TraceError(f"{path}: corrupt MCAP file: the summary section's checksum does not match "
                             f"(footer 0x{summary_crc:08x}, computed 0x{crc:08x})")


def _read_records(path: Path) -> _Records:
    """Every record of the file, checksums checked; raises TraceError on a bad file.

    The file must end where its first footer's closing magic ends (so no trailing bytes, and not
    two MCAP files one after the other), and the summary's checksum must match
    (:func:`_check_ending`).
    """
    rec = _Records()
    with _reading(path), open(path, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        footer = in_summary = False
        try:
            for r in StreamReader(f, validate_crcs=True, record_size_limit=_MAX_RECORD_BYTES).records:
                if isinstance(r, Message):
                    rec.messages.setdefault(r.channel_id, []).append(r)
                elif isinstance(r, Channel):
                    rec.channels[r.id] = r
                elif isinstance(r, Schema):
                    rec.schemas[r.id] = r
                elif isinstance(r, Attachment):
                    rec.attachments[r.name] = r
                elif isinstance(r, Metadata):
                    rec.metadata[r.name] = dict(r.metadata)
                elif isinstance(r, DataEnd):
                    in_summary = True
                elif isinstance(r, Footer):
                    footer = True
        except (McapError, ValueError, struct.error, EOFError, RuntimeError, IndexError, KeyError):
            if in_summary:  # a damaged summary record: its checksum says so, if the file still ends right
                _check_ending(path, f, size)
            raise
        if not footer:
            raise TraceError(f"{path}: truncated MCAP file (no footer)")
        end = f.tell()  # where the footer's closing magic ends
        if end != size:
            f.seek(end)
            what = ("another MCAP file: two files joined?" if f.read(len(_MAGIC)) == _MAGIC
                    else "stray bytes")
            raise TraceError(f"{path}: corrupt MCAP file: {size - end} bytes follow its footer ({what}); "
                             "a trace ends with its footer and the closing magic bytes")
        _check_ending(path, f, size)
    return rec


def read_metadata(path: str | Path) -> dict[str, str]:
    """The ``ast_toolkit.trace`` metadata record alone, from the file's summary (fast: no messages read).

    Raises:
        TraceError: missing file, not MCAP, no summary, or not an ast_toolkit trace.
    """
    path = Path(path)
    with _reading(path, "truncated or corrupt MCAP file"), open(path, "rb") as f:
        f.seek(0)
        if f.read(len(_MAGIC)) != _MAGIC:
            raise InvalidMagic(b"")
        _check_ending(path, f, os.fstat(f.fileno()).st_size)
        f.seek(0)
        records = {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}
    meta = records.get(METADATA_NAME)
    if meta is None or meta.get("format") != FORMAT:
        raise TraceError(
            f"{path}: an MCAP file, but not an ast_toolkit trace (no {METADATA_NAME!r} metadata record)"
        )
    return meta


def _decoder(path: Path, rec: _Records, channel: Channel, expected: str):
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


def _frames_from_channels(path: Path, rec: _Records, columns: tuple[str, ...], frames: int) -> np.ndarray:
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
    if "t_s" in index:  # each frame's message is logged at its frame's time (_ns), as the writer does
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


def _events(path: Path, rec: _Records) -> list[Event]:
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


def _text_attachment(path: Path, rec: _Records, name: str) -> str:
    att = rec.attachments.get(name)
    if att is None:
        raise TraceError(f"{path}: no {name!r} attachment")
    try:
        return bytes(att.data).decode("utf-8")
    except UnicodeDecodeError:
        raise TraceError(f"{path}: attachment {name!r} is not UTF-8 text") from None


def _check_data_attachment(path: Path, rec: _Records, columns: tuple[str, ...], data: np.ndarray) -> None:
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
    """Read a trace written by :func:`write_trace`.

    Every checksum is checked, the file must end at its footer, every frame's message must carry its
    frame's time, and the data the per-frame channels give must be the array written: its digest
    (format 3), or the data attachment bit for bit (formats 1 and 2). About 0.1 s for a
    7,400-frame episode. Traces of formats 2 and 1 (five flat channels) read too.

    Raises:
        TraceError: the file is missing, not MCAP, truncated, corrupt, not an ast_toolkit trace, of
            a newer format, or inconsistent; the message names the file and what is wrong.
    """
    path = Path(path)
    rec = _read_records(path)
    meta = rec.metadata.get(METADATA_NAME)
    if meta is None or meta.get("format") != FORMAT:
        raise TraceError(
            f"{path}: an MCAP file, but not an ast_toolkit trace (no {METADATA_NAME!r} metadata record)"
        )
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
    )
