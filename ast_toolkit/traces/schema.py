"""The protobuf messages of a trace, built from the episode's columns.

Every column of :data:`~ast_toolkit.contract.COLUMNS` is a ``double`` field, named as the column
(units in the name), of one group message; the groups are the submessages of one per-frame message,
``Frame``, on one channel, ``/frame``. So a trace holds each value as the simulation produced it
(proto3 keeps ``-0.0`` and NaN payloads), and a plot path in Foxglove reads ``/frame.monitor.d_deg``
or ``/frame.com.order_deg``. The messages are defined here as a ``FileDescriptorProto`` rather than
a ``.proto`` compiled by ``protoc``: no generated code to keep in step with the protobuf runtime, and
a new column joins its group's message by itself.

``Frame`` (channel ``/frame``, one message per frame), submessages (field: message, fields):

* ``aircraft``: ``AircraftState``, the true state at the frame's start (``AIRCRAFT_COLUMNS``);
* ``adversary``: ``AdversaryAction``, the action (u, delay) and what it became (``ACTION_COLUMNS``);
* ``com``, ``mon``: ``LaneState``, a lane's samples (u, q, radio altitude, strut), mode
  (0 FLIGHT, 1 FLARE, 2 GROUND), integrator and order (``LANE_FIELDS``);
* ``monitor``: ``MonitorState``, d, the monitor's count and tripped flag (``MONITOR_COLUMNS``).

One message per frame rather than one per group and frame (format 1 has five channels,
``/aircraft``, ``/adversary``, ``/lane/com``, ``/lane/mon``, ``/monitor``): the pure-Python MCAP
writer's cost is per message, so five times fewer messages, with the ``Frame`` reused from frame to
frame (:func:`ast_toolkit.traces.write._frame_payloads`), make writing a trace several times faster
(the reference data ``reports/benchmarks/traces/`` has the times). Foxglove and Rerun both decode
the nested message (Rerun: one struct column, a struct per group).

``/events``: ``Event``, one per episode event: simulated time, kind, evidence as JSON. Viewers also
get the events as ``foxglove.Log`` on ``/log`` (Foxglove's Log panel; Rerun turns that schema into a
text log).
"""

from __future__ import annotations

import functools
import hashlib
import re
from dataclasses import dataclass

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from google.protobuf.message import Message

from ast_toolkit.contract import ACTION_COLUMNS, AIRCRAFT_COLUMNS, COLUMNS, LANE_FIELDS, MONITOR_COLUMNS

PACKAGE = "ast_toolkit.trace"
PROTO_FILE = "ast_toolkit/trace.proto"
FRAME_TOPIC = "/frame"
FRAME_MESSAGE = f"{PACKAGE}.Frame"
EVENTS_TOPIC = "/events"
LOG_TOPIC = "/log"
#: The signals the lanes' laws expose: one message a frame on ``/fcc/signals``
#: (:func:`signals_message`: a submessage per lane, ``com`` and ``mon``, a ``double`` field per
#: signal), at the frame's time with the frame index as sequence.
SIGNALS_TOPIC = "/fcc/signals"
#: The channel metadata key of the signals channel: ``{"com": [names], "mon": [names]}``, in field order, as JSON.
SIGNAL_NAMES_KEY = "ast_toolkit.signals"


@dataclass(frozen=True)
class FrameGroup:
    """One submessage of ``Frame``: a message with a ``double`` field per episode column.

    Attributes:
        field: its field name in ``Frame``, e.g. ``com`` (a Foxglove path reads ``/frame.com.order_deg``).
        message: the message's full protobuf name, e.g. ``ast_toolkit.trace.LaneState``.
        columns: the episode columns it carries, in field order.
        fields: the field names, one per column (the column name without a lane prefix).
    """

    field: str
    message: str
    columns: tuple[str, ...]
    fields: tuple[str, ...]


FRAME_GROUPS: tuple[FrameGroup, ...] = (
    FrameGroup("aircraft", f"{PACKAGE}.AircraftState", AIRCRAFT_COLUMNS, AIRCRAFT_COLUMNS),
    FrameGroup("adversary", f"{PACKAGE}.AdversaryAction", ACTION_COLUMNS, ACTION_COLUMNS),
    FrameGroup("com", f"{PACKAGE}.LaneState", tuple(f"com_{f}" for f in LANE_FIELDS), LANE_FIELDS),
    FrameGroup("mon", f"{PACKAGE}.LaneState", tuple(f"mon_{f}" for f in LANE_FIELDS), LANE_FIELDS),
    FrameGroup("monitor", f"{PACKAGE}.MonitorState", MONITOR_COLUMNS, MONITOR_COLUMNS),
)
#: The columns ``Frame`` carries, in the order of its leaf fields (group by group, field by field).
FRAME_COLUMNS: tuple[str, ...] = tuple(c for g in FRAME_GROUPS for c in g.columns)

if sorted(FRAME_COLUMNS) != sorted(COLUMNS):  # a new column group must be given a submessage here
    raise RuntimeError(f"Frame does not carry the episode columns exactly once: {FRAME_COLUMNS} vs {COLUMNS}")

_F = descriptor_pb2.FieldDescriptorProto


def _file_descriptor() -> descriptor_pb2.FileDescriptorProto:
    fdp = descriptor_pb2.FileDescriptorProto(name=PROTO_FILE, package=PACKAGE, syntax="proto3")
    seen: set[str] = set()
    for group in FRAME_GROUPS:
        short = group.message.rsplit(".", 1)[1]
        if short in seen:
            continue
        seen.add(short)
        msg = fdp.message_type.add(name=short)
        for number, name in enumerate(group.fields, start=1):
            msg.field.add(name=name, number=number, type=_F.TYPE_DOUBLE, label=_F.LABEL_OPTIONAL)
    frame = fdp.message_type.add(name=FRAME_MESSAGE.rsplit(".", 1)[1])
    for number, group in enumerate(FRAME_GROUPS, start=1):
        frame.field.add(name=group.field, number=number, type=_F.TYPE_MESSAGE, type_name=f".{group.message}",
                        label=_F.LABEL_OPTIONAL)
    event = fdp.message_type.add(name="Event")
    event.field.add(name="time_s", number=1, type=_F.TYPE_DOUBLE, label=_F.LABEL_OPTIONAL)
    event.field.add(name="kind", number=2, type=_F.TYPE_STRING, label=_F.LABEL_OPTIONAL)
    event.field.add(name="evidence_json", number=3, type=_F.TYPE_STRING, label=_F.LABEL_OPTIONAL)
    return fdp


_POOL = descriptor_pool.DescriptorPool()
_POOL.Add(_file_descriptor())


def message_class(full_name: str) -> type[Message]:
    """The generated message class of ``full_name`` (e.g. ``ast_toolkit.trace.LaneState``)."""
    return message_factory.GetMessageClass(_POOL.FindMessageTypeByName(full_name))


def signal_field(name: str, taken: set[str]) -> str:
    """A protobuf field name for the signal ``name`` (its letters, digits and underscores; unique)."""
    field = re.sub(r"\W", "_", name) or "signal"
    if field[0].isdigit():
        field = f"s_{field}"
    base, n = field, 1
    while field in taken:
        n += 1
        field = f"{base}_{n}"
    taken.add(field)
    return field


@functools.cache
def signals_message(com: tuple[str, ...], mon: tuple[str, ...]) -> tuple[type[Message], dict[str, tuple[str, ...]]]:
    """The message of the lanes' signals: ``LaneSignals`` with a submessage per lane that has
    signals (``com``, ``mon``), a ``double`` field per signal, in a file of its own named by a digest
    of the names; and each lane's field names, in the order of its signals."""
    names = {"com": com, "mon": mon}
    digest = hashlib.sha256(repr(names).encode()).hexdigest()[:12]
    package = f"{PACKAGE}.signals_{digest}"
    fdp = descriptor_pb2.FileDescriptorProto(name=f"ast_toolkit/signals_{digest}.proto", package=package,
                                             syntax="proto3")
    top = fdp.message_type.add(name="LaneSignals")
    fields: dict[str, tuple[str, ...]] = {}
    for number, (lane, lane_names) in enumerate(names.items(), start=1):
        if not lane_names:
            continue
        taken: set[str] = set()
        fields[lane] = tuple(signal_field(n, taken) for n in lane_names)
        sub = fdp.message_type.add(name=f"{lane.capitalize()}Signals")
        for k, field in enumerate(fields[lane], start=1):
            sub.field.add(name=field, number=k, type=_F.TYPE_DOUBLE, label=_F.LABEL_OPTIONAL)
        top.field.add(name=lane, number=number, type=_F.TYPE_MESSAGE, type_name=f".{package}.{sub.name}",
                      label=_F.LABEL_OPTIONAL)
    pool = descriptor_pool.DescriptorPool()
    pool.Add(fdp)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(f"{package}.LaneSignals")), fields


FrameMessage = message_class(FRAME_MESSAGE)
EventMessage = message_class(f"{PACKAGE}.Event")
