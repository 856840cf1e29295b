"""Traces: MCAP round trip, bit-exact replay, unreadable files, atomic writes, Rerun review.

Everything runs against the real JSBSim. The episodes are short on purpose: ``BangBang()`` trips
the monitor in 6 frames and ``Integrator()`` in 445; the nominal landing (7,900 frames, shared
with other tests) brings touchdown, mode-change and ground-spoiler events.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import struct
import subprocess
import sys
import zlib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from foxglove_schemas_protobuf.Log_pb2 import Log
from google.protobuf.descriptor_pb2 import FileDescriptorSet
from mcap.reader import make_reader
from mcap.writer import Writer as McapWriter
from mcap_protobuf.decoder import DecoderFactory
from mcap_protobuf.schema import build_file_descriptor_set
from typer.testing import CliRunner

import ast_toolkit
from ast_toolkit.cli import app
from ast_toolkit.contract import COLUMN_INDEX, COLUMNS, Event
from ast_toolkit.policies import NOMINAL
from ast_toolkit.policies.attacks import BangBang, Integrator
from ast_toolkit.sim.core import rollout
from ast_toolkit.traces import TraceError, read_metadata, read_trace, write_trace
from ast_toolkit.traces.schema import FRAME_COLUMNS, FRAME_GROUPS, FrameMessage, message_class
from ast_toolkit.traces.write import _frame_payloads

ROOT = Path(__file__).resolve().parents[1]
runner = CliRunner()
#: A format-2 trace (one /frame channel, LZ4 chunks, the data again as the raw attachment
#: episode_data.f64le), written by the code of commit 7f5107e (run with that tree on PYTHONPATH):
#:   sc = load_scenario("scenarios/a320_landing.toml").with_updates(
#:       {"aircraft.h_agl_ft": 200.0, "monitor.threshold_deg": 0.5})
#:   write_trace("tests/data/trace_format2.mcap", rollout(Integrator(), sc, 0), sc, Integrator(), seed=0,
#:               attacker="scripted", extra_metadata={"episode": 1})
#: 60 frames (the integrator trips the lowered threshold), 41 kB.
FORMAT2_TRACE = ROOT / "tests" / "data" / "trace_format2.mcap"


def _bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)


def _rerun_cli() -> str:
    exe = Path(sys.executable).with_name("rerun")
    found = str(exe) if exe.exists() else shutil.which("rerun")
    assert found, "the rerun CLI (installed with rerun-sdk) is missing"
    return found


@pytest.fixture(scope="module")
def integrator(scripted):
    return scripted("integrator")


@pytest.fixture(scope="module")
def bangbang(scenario):
    return rollout(BangBang(), scenario, 3)


@pytest.fixture(scope="module")
def integrator_trace(tmp_path_factory, integrator, scenario) -> Path:
    path = tmp_path_factory.mktemp("traces") / "integrator.mcap"
    return write_trace(path, integrator, scenario, Integrator(), seed=0, attacker="scripted")


@pytest.fixture(scope="module")
def bangbang_trace(tmp_path_factory, bangbang, scenario) -> Path:
    path = tmp_path_factory.mktemp("traces") / "bangbang.mcap"
    return write_trace(path, bangbang, scenario, BangBang(), seed=3)


# -- round trip ------------------------------------------------------------------------------


@pytest.mark.parametrize("which", ["integrator", "nominal"])
def test_a_trace_reads_back_bit_for_bit(which, request, scenario, tmp_path):
    import jsbsim

    episode = request.getfixturevalue(which)
    policy = Integrator() if which == "integrator" else NOMINAL
    path = write_trace(tmp_path / f"{which}.mcap", episode, scenario, policy, seed=0, attacker="cma-es",
                       extra_metadata={"generation": 7, "note": "best"})
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"{which}.mcap"]  # no temporary file left

    tr = read_trace(path)
    assert tr.columns == COLUMNS
    assert tr.data.shape == episode.data.shape
    assert np.array_equal(_bits(tr.data), _bits(episode.data))
    assert [(e.time_s, e.kind, e.evidence) for e in tr.events] == [
        (e.time_s, e.kind, json.loads(json.dumps(e.evidence))) for e in episode.events
    ]
    assert tr.seed == 0 and tr.attacker == "cma-es"
    assert tr.toolkit_version == ast_toolkit.__version__ and tr.jsbsim_version == jsbsim.__version__
    assert tr.scenario == scenario and tr.scenario_toml == scenario.to_toml()
    assert tr.policy_spec == policy.spec()
    assert tr.extra_metadata == {"generation": "7", "note": "best"}
    assert tr.summary == json.loads(json.dumps(episode.summary()))
    # The record is an Episode again: same summary, same oracles.
    again = tr.episode()
    assert again.summary() == tr.summary
    assert again.failures == episode.failures
    if which == "nominal":
        assert {"touchdown", "mode_com", "mode_mon", "ground_spoilers"} <= {e.kind for e in tr.events}
    else:
        assert episode.end_reason == "trip" and [e.kind for e in tr.events] == ["monitor_trip"]


def test_channels_are_protobuf_with_schemas_and_simulated_time(integrator_trace, integrator):
    with open(integrator_trace, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        topics = {ch.topic: ch for ch in summary.channels.values()}
        assert set(topics) == {"/frame", "/events", "/log", "/fcc/signals"}
        for ch in summary.channels.values():
            schema = summary.schemas[ch.schema_id]
            assert ch.message_encoding == "protobuf" and schema.encoding == "protobuf"
            fds = FileDescriptorSet.FromString(schema.data)
            assert schema.name.rsplit(".", 1)[1] in {m.name for f in fds.file for m in f.message_type}
        assert summary.schemas[topics["/frame"].schema_id].name == "ast_toolkit.trace.Frame"
        assert topics["/frame"].metadata["ast_toolkit.columns"] == ",".join(FRAME_COLUMNS)
        assert summary.statistics.channel_message_counts[topics["/frame"].id] == integrator.frames
        assert summary.schemas[topics["/log"].schema_id].name == "foxglove.Log"
        # The lanes' exposed signals, read by the MCAP library's own protobuf decoder: /fcc/signals.mon.bias_deg.
        assert json.loads(topics["/fcc/signals"].metadata["ast_toolkit.signals"]) == {
            "com": ["mode", "integrator_deg", "bias_deg", "flare_time_s", "wow_frames", "air_frames"],
            "mon": ["mode", "integrator_deg", "bias_deg", "flare_time_s", "wow_frames", "air_frames"]}
        signals = [(m.sequence, decoded) for _, _, m, decoded in reader.iter_decoded_messages(topics=["/fcc/signals"])]
        assert [k for k, _ in signals] == list(range(integrator.frames))
        assert [s.mon.integrator_deg for _, s in signals] == integrator["mon_integrator_deg"].tolist()
        assert [s.com.air_frames for _, s in signals] == integrator.signals["com.air_frames"].tolist()

        d, order, lanes = [], [], set()
        for _, channel, message, decoded in reader.iter_decoded_messages(topics=["/frame", "/log"]):
            if channel.topic == "/frame":
                k = message.sequence
                assert message.log_time == message.publish_time == round(integrator["t_s"][k] * 1e9)
                assert [f.name for f, _ in decoded.ListFields()] == [g.field for g in FRAME_GROUPS]
                d.append(decoded.monitor.d_deg)  # Foxglove: /frame.monitor.d_deg
                order.append(decoded.com.order_deg)
                lanes.add(decoded.mon.DESCRIPTOR.full_name)
            else:
                assert decoded.DESCRIPTOR.full_name == "foxglove.Log" and decoded.message.startswith("monitor_trip: d_deg = ")
                assert decoded.level == Log.WARNING
                assert message.log_time == round(integrator.events[0].time_s * 1e9)
    assert np.array_equal(_bits(np.array(d)), _bits(integrator["d_deg"]))
    assert np.array_equal(_bits(np.array(order)), _bits(integrator["com_order_deg"]))
    assert lanes == {"ast_toolkit.trace.LaneState"}


def test_frame_messages_are_those_built_anew_from_each_row():
    """The writer reuses one Frame and sets only what changed: the bytes must be a fresh Frame's,
    through -0.0, NaN payloads, infinities, subnormals and values going back to +0.0."""
    rng = np.random.default_rng(7)
    special = np.array([0.0, -0.0, np.inf, -np.inf, 5e-324, 1.0, 1.0, -2.5,
                        struct.unpack("<d", struct.pack("<Q", 0x7FF8_0000_0000_0001))[0],
                        struct.unpack("<d", struct.pack("<Q", 0xFFF0_0000_0000_0002))[0]])
    data = rng.choice(special, size=(60, len(COLUMNS)))
    data[20:30] = data[19]  # frames where nothing changes
    data[40] = 0.0  # a frame of all +0.0: every group still present, empty
    payloads = _frame_payloads(data)
    assert len(payloads) == data.shape[0]
    for k, row in enumerate(data):
        fresh = FrameMessage(**{
            g.field: message_class(g.message)(**{f: row[COLUMN_INDEX[c]] for f, c in zip(g.fields, g.columns, strict=True)})
            for g in FRAME_GROUPS
        })
        assert payloads[k] == fresh.SerializeToString(), k
        back = FrameMessage.FromString(payloads[k])
        got = [getattr(getattr(back, g.field), f) for g in FRAME_GROUPS for f in g.fields]
        assert np.array_equal(_bits(np.array(got)), _bits(row[[COLUMN_INDEX[c] for c in FRAME_COLUMNS]])), k


def _format1_copy(trace_path: Path, out: Path) -> Path:
    """The trace rewritten in format 1: the same records, but five flat per-frame channels."""
    tr = read_trace(trace_path)
    with open(trace_path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        attachments = [(a.name, a.media_type, bytes(a.data)) for a in reader.iter_attachments()]
        events = [(ch.topic, m) for _, ch, m in reader.iter_messages(topics=["/events", "/log"])]
    metadata["ast_toolkit.trace"]["format_version"] = "1"
    del metadata["ast_toolkit.trace"]["data_sha256"]
    attachments.append(("episode_data.f64le", "application/octet-stream", tr.data.astype("<f8").tobytes()))
    old_topics = {"aircraft": "/aircraft", "adversary": "/adversary", "com": "/lane/com", "mon": "/lane/mon",
                  "monitor": "/monitor"}
    with open(out, "wb") as f:
        w = McapWriter(f, enable_data_crcs=True)
        w.start()
        for name, meta in metadata.items():
            w.add_metadata(name, meta)
        for name, media_type, data in attachments:
            w.add_attachment(0, 0, name, media_type, data)
        ids = {}
        for g in FRAME_GROUPS:
            cls = message_class(g.message)
            sid = w.register_schema(g.message, "protobuf", build_file_descriptor_set(cls).SerializeToString())
            ids[g.field] = (w.register_channel(old_topics[g.field], "protobuf", sid,
                                               {"ast_toolkit.columns": ",".join(g.columns)}), cls)
        for topic in ("/events", "/log"):
            ch = next(c for c in summary.channels.values() if c.topic == topic)
            schema = summary.schemas[ch.schema_id]
            ids[topic] = w.register_channel(topic, "protobuf", w.register_schema(schema.name, "protobuf", schema.data))
        for k in range(tr.frames):
            ns = round(tr["t_s"][k] * 1e9)
            for g in FRAME_GROUPS:
                channel_id, cls = ids[g.field]
                msg = cls(**{f: tr[c][k] for f, c in zip(g.fields, g.columns, strict=True)})
                w.add_message(channel_id, ns, msg.SerializeToString(), ns, k)
        for topic, m in events:
            w.add_message(ids[topic], m.log_time, m.data, m.publish_time)
        w.finish()
    return out


def test_a_format_1_trace_still_reads_and_replays(integrator_trace, integrator, tmp_path):
    """Traces of runs saved before the one /frame channel (five flat channels) read as ever."""
    old = _format1_copy(integrator_trace, tmp_path / "format1.mcap")
    with open(old, "rb") as f:
        assert {c.topic for c in make_reader(f).get_summary().channels.values()} == {
            "/aircraft", "/adversary", "/lane/com", "/lane/mon", "/monitor", "/events", "/log"}
    tr = read_trace(old)
    assert tr.metadata["format_version"] == "1"
    assert np.array_equal(_bits(tr.data), _bits(integrator.data))
    assert [e.kind for e in tr.events] == ["monitor_trip"]
    result = runner.invoke(app, ["replay", str(old)])
    assert result.exit_code == 0 and "replay identical bit for bit" in result.output, result.output


def test_a_format_2_trace_still_reads_and_replays(scenario):
    """Traces of format 2, written by the code before format 3 (fixture above), read and replay."""
    with open(FORMAT2_TRACE, "rb") as f:
        reader = make_reader(f)
        assert [a.name for a in reader.iter_attachments()] == ["scenario.toml", "policy.json", "episode_data.f64le"]
        assert {c.compression for c in reader.get_summary().chunk_indexes} == {"lz4"}
    tr = read_trace(FORMAT2_TRACE)
    assert tr.metadata["format_version"] == "2" and "data_sha256" not in tr.metadata
    assert tr.frames == 60 and tr.columns == COLUMNS and [e.kind for e in tr.events] == ["monitor_trip"]
    assert tr.extra_metadata == {"episode": "1"} and tr.attacker == "scripted"
    # written when the default campaign was CMA-ES, 400 episodes: the trace holds its scenario as it was
    sc = scenario.with_updates({"aircraft.h_agl_ft": 200.0, "monitor.threshold_deg": 0.5,
                                "campaign.agent": "cmaes", "campaign.episodes": 400})
    assert tr.scenario == sc and tr.policy_spec == Integrator().spec()
    assert np.array_equal(_bits(tr.data), _bits(rollout(Integrator(), sc, 0).data))
    result = runner.invoke(app, ["replay", str(FORMAT2_TRACE)])
    assert result.exit_code == 0 and "replay identical bit for bit: 60 frames" in result.output, result.output


def test_a_trace_holds_its_data_once_in_zstd_chunks(nominal, scenario, tmp_path):
    """Format 3: no raw data attachment beside the /frame messages, which hold the data; zstd chunks.
    The nominal landing's trace is under 1.5 MB per simulated minute (format 2: 3.4)."""
    path = write_trace(tmp_path / "nominal.mcap", nominal, scenario, NOMINAL, seed=0)
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert [a.name for a in reader.iter_attachments()] == ["scenario.toml", "policy.json"]
        chunks = reader.get_summary().chunk_indexes
        assert chunks and {c.compression for c in chunks} == {"zstd"}
    size_mb_per_min = path.stat().st_size / 1e6 / (nominal.frames * scenario.fcc.frame_s / 60)
    assert 0.8 < size_mb_per_min < 1.5, size_mb_per_min
    tr = read_trace(path)
    assert tr.metadata["format_version"] == "3"
    assert tr.metadata["data_sha256"] == hashlib.sha256(nominal.data.astype("<f8").tobytes()).hexdigest()
    assert np.array_equal(_bits(tr.data), _bits(nominal.data))


def _rewritten(trace_path: Path, out: Path, frame: int, payload=None, log_time_ns: int | None = None) -> Path:
    """The trace copied record by record, with one /frame message's payload or log time replaced."""
    with open(trace_path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        attachments = [(a.name, a.media_type, bytes(a.data)) for a in reader.iter_attachments()]
        messages = list(reader.iter_messages(log_time_order=False))
    with open(out, "wb") as f:
        w = McapWriter(f)
        w.start()
        for name, meta in metadata.items():
            w.add_metadata(name, meta)
        for name, media_type, data in attachments:
            w.add_attachment(0, 0, name, media_type, data)
        sids = {i: w.register_schema(sc.name, sc.encoding, sc.data) for i, sc in summary.schemas.items()}
        cids = {i: w.register_channel(ch.topic, ch.message_encoding, sids[ch.schema_id], ch.metadata)
                for i, ch in summary.channels.items()}
        for _, ch, m in messages:
            data, log_time = m.data, m.log_time
            if ch.topic == "/frame" and m.sequence == frame:
                data = data if payload is None else payload(data)
                log_time = log_time if log_time_ns is None else log_time_ns
            w.add_message(cids[ch.id], log_time, data, m.publish_time, m.sequence)
        w.finish()
    return out


def test_a_frame_message_that_is_not_the_data_written_is_an_inconsistent_trace_exit_2(integrator_trace, tmp_path):
    """The metadata's digest of the episode's array catches a /frame message that holds another value
    (a rewrite with valid checksums), and each message must be logged at its frame's t_s."""
    def nudged(data: bytes) -> bytes:
        msg = FrameMessage.FromString(data)
        msg.monitor.d_deg = np.nextafter(msg.monitor.d_deg, np.inf)
        return msg.SerializeToString()

    assert read_trace(_rewritten(integrator_trace, tmp_path / "same.mcap", 100)).frames == 445  # the copy reads
    path = _rewritten(integrator_trace, tmp_path / "nudged.mcap", 100, payload=nudged)
    with pytest.raises(TraceError, match=r"inconsistent trace: the data its /frame messages hold is not the data written"):
        read_trace(path)
    result = runner.invoke(app, ["replay", str(path)])
    assert result.exit_code == 2 and "inconsistent trace" in result.output and "Traceback" not in result.output

    t_ns = round(read_trace(integrator_trace)["t_s"][100] * 1e9)
    path = _rewritten(integrator_trace, tmp_path / "late.mcap", 100, log_time_ns=t_ns + 1)
    with pytest.raises(TraceError, match=rf"on /frame, frame 100's message is logged at {t_ns + 1} ns, and its t_s is 1\.0"):
        read_trace(path)


def test_rerun_decodes_every_channel_of_the_mcap(integrator_trace, tmp_path):
    """Rerun opens MCAP itself: its protobuf decoder must take our channels, not the raw fallback,
    and take the nested Frame apart into its groups' fields."""
    rrd = tmp_path / "converted.rrd"
    rerun = _rerun_cli()
    subprocess.run([rerun, "mcap", "convert", "--disable-raw-fallback", str(integrator_trace), "-o", str(rrd)],
                   check=True, capture_output=True, timeout=60)
    printed = subprocess.run([rerun, "rrd", "print", "-vvv", str(rrd)], check=True, capture_output=True, text=True,
                             timeout=60).stdout
    for name in ("Frame", "Event"):
        assert f"ast_toolkit.trace.{name}:message" in printed
    for g in FRAME_GROUPS:  # the Arrow type of /frame: a struct per group, a Float64 per field
        fields = ", ".join(f'"{f}": non-null Float64' for f in g.fields)
        assert f'"{g.field}": Struct({fields})' in printed, g.field
    assert "TextLog:text" in printed  # foxglove.Log -> a Rerun text log
    assert "McapMessage" not in printed


def test_write_trace_rejects_a_seed_that_is_not_the_episodes(integrator, scenario, tmp_path):
    with pytest.raises(ValueError, match="seed 1 is not the episode's seed 0"):
        write_trace(tmp_path / "x.mcap", integrator, scenario, Integrator(), seed=1)
    assert list(tmp_path.iterdir()) == []


# -- atomic writes ---------------------------------------------------------------------------

_FAILING_WRITE = """
import resource, signal, sys
from ast_toolkit.traces import read_trace, write_trace
tr = read_trace(sys.argv[1])
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails with EFBIG instead
resource.setrlimit(resource.RLIMIT_FSIZE, (20_000, 20_000))
for target in sys.argv[2:]:
    try:
        write_trace(target, tr.episode(), tr.scenario, tr.policy_spec, seed=tr.seed)
        print("written", target)
    except OSError as err:
        print("failed", err.errno)
"""


def test_a_write_that_fails_midway_leaves_no_file_and_keeps_the_old_one(integrator_trace, tmp_path):
    """A real failure: the file-size limit stops the write after 20 kB, in the middle of the trace."""
    assert integrator_trace.stat().st_size > 60_000
    old = tmp_path / "old.mcap"
    shutil.copy(integrator_trace, old)
    before = old.read_bytes()
    new = tmp_path / "new.mcap"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-c", _FAILING_WRITE, str(integrator_trace), str(new), str(old)],
                         capture_output=True, text=True, timeout=120, env=env, check=True).stdout
    assert out.split() == ["failed", "27", "failed", "27"]  # EFBIG, twice
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old.mcap"]
    assert old.read_bytes() == before


# -- replay ----------------------------------------------------------------------------------


def test_replay_of_a_trace_is_identical_exit_0(integrator_trace, integrator):
    result = runner.invoke(app, ["replay", str(integrator_trace)])
    assert result.exit_code == 0, result.output
    assert "replay identical bit for bit" in result.output
    assert f"{integrator.frames} frames" in result.output and "1 events" in result.output


def _altered(episode, frame: int, column: str):
    data = episode.data.copy()
    data[frame, COLUMN_INDEX[column]] = np.nextafter(data[frame, COLUMN_INDEX[column]], np.inf)
    return replace(episode, data=data)


def test_replay_names_the_first_frame_and_column_that_differ_exit_1(bangbang, scenario, tmp_path):
    path = write_trace(tmp_path / "d.mcap", _altered(bangbang, 3, "d_deg"), scenario, BangBang(), seed=3)
    result = runner.invoke(app, ["replay", str(path)])
    assert result.exit_code == 1, result.output
    assert "replay differs" in result.output
    assert "frame 3 (t = 0.030 s), column d_deg" in result.output
    assert "d_deg: differs" in result.output
    assert "Traceback" not in result.output

    # A column other than d: d is still identical, and the message says so.
    path = write_trace(tmp_path / "theta.mcap", _altered(bangbang, 2, "theta_deg"), scenario, BangBang(), seed=3)
    result = runner.invoke(app, ["replay", str(path)])
    assert result.exit_code == 1, result.output
    assert "frame 2 (t = 0.020 s), column theta_deg" in result.output
    assert "d_deg: identical over every frame" in result.output


def test_replay_names_the_first_event_that_differs_exit_1(bangbang, scenario, tmp_path):
    trip = bangbang.events[0]
    moved = Event(trip.time_s, trip.kind, {**trip.evidence, "d_deg": trip.evidence["d_deg"] * 2})
    path = write_trace(tmp_path / "ev.mcap", replace(bangbang, events=[moved]), scenario, BangBang(), seed=3)
    result = runner.invoke(app, ["replay", str(path)])
    assert result.exit_code == 1, result.output
    assert "first difference in events: event 0" in result.output
    assert "d_deg: identical over every frame" in result.output
    assert "first difference in data" not in result.output


# -- files that are not traces ---------------------------------------------------------------


def _plain_mcap(path: Path) -> Path:
    with open(path, "wb") as f:
        w = McapWriter(f)
        w.start()
        sid = w.register_schema("x", "jsonschema", b"{}")
        cid = w.register_channel("/x", "json", sid)
        w.add_message(cid, 0, b"{}", 0)
        w.finish()
    return path


@pytest.mark.parametrize("case, expected", [
    ("missing", "trace file not found"),
    ("truncated", "truncated MCAP file"),
    ("random", "not an MCAP file"),
    ("flipped", "corrupt MCAP file"),
    ("foreign", "not an ast_toolkit trace"),
    ("folder", "is a folder"),
    ("unknown_policy", "unknown policy kind 'laser'"),
])
def test_replay_of_an_unreadable_file_is_one_clear_message_exit_2(case, expected, integrator_trace, bangbang,
                                                                   scenario, tmp_path):
    path = tmp_path / f"{case}.mcap"
    raw = integrator_trace.read_bytes()
    if case == "truncated":
        path.write_bytes(raw[: len(raw) // 2])
    elif case == "random":
        path.write_bytes(np.random.default_rng(0).bytes(5000))
    elif case == "flipped":
        middle = len(raw) // 2
        path.write_bytes(raw[:middle] + bytes([raw[middle] ^ 0xFF]) + raw[middle + 1:])
    elif case == "foreign":
        _plain_mcap(path)
    elif case == "folder":
        path.mkdir()
    elif case == "unknown_policy":
        write_trace(path, bangbang, scenario, {"kind": "laser", "params": {}}, seed=3)
    result = runner.invoke(app, ["replay", str(path)])
    assert result.exit_code == 2, result.output
    assert expected in result.output
    assert str(path) in result.output.replace("\n", "")
    assert "Traceback" not in result.output
    assert isinstance(result.exception, SystemExit)


def _summary_start(raw: bytes) -> int:
    """The footer's summary_start: the footer is the last 29 bytes before the closing 8-byte magic."""
    return struct.unpack("<Q", raw[-8 - 20: -8 - 12])[0]


def test_a_byte_changed_in_the_summary_or_footer_is_caught_by_the_summary_checksum(bangbang_trace, tmp_path):
    """mcap's reader skips the summary when reading through and checks no summary CRC: flipping a
    byte anywhere from the summary's start to the footer's CRC was accepted, whatever it hit."""
    raw = bangbang_trace.read_bytes()
    start, crc_at = _summary_start(raw), len(raw) - 8 - 4
    positions = sorted({*np.linspace(start, crc_at + 3, 12).astype(int).tolist(), crc_at - 9})  # last: in summary_start
    assert positions[0] == start and positions[-1] == crc_at + 3 and len(positions) == 13
    for at in positions:
        path = tmp_path / f"flipped_at_{at}.mcap"
        path.write_bytes(raw[:at] + bytes([raw[at] ^ 0x10]) + raw[at + 1:])
        for read in (read_trace, read_metadata):
            with pytest.raises(TraceError) as err:
                read(path)
            message = str(err.value)
            assert message.startswith(f"{path}: corrupt MCAP file: ") and "\n" not in message, (at, message)
            assert ("summary section's checksum does not match" in message
                    or "footer points outside the file" in message), (at, message)
    assert "summary section's checksum does not match" in message  # the last one: in the CRC itself
    result = runner.invoke(app, ["replay", str(tmp_path / f"flipped_at_{start}.mcap")])
    assert result.exit_code == 2 and "summary section's checksum does not match" in result.output, result.output
    assert result.output.startswith("error: ") and result.output.count("\n") == 1  # one line
    assert "Traceback" not in result.output


@pytest.mark.parametrize("case, expected", [
    ("trailing", "8 bytes follow its footer (stray bytes)"),
    ("doubled", "bytes follow its footer (another MCAP file: two files joined?)"),
])
def test_a_trace_must_end_at_its_footer_exit_2(case, expected, bangbang_trace, tmp_path):
    raw = bangbang_trace.read_bytes()
    path = tmp_path / f"{case}.mcap"
    path.write_bytes(raw + (b"garbage!" if case == "trailing" else raw))
    with pytest.raises(TraceError) as err:
        read_trace(path)
    assert str(err.value).startswith(f"{path}: corrupt MCAP file: ") and expected in str(err.value)
    assert "\n" not in str(err.value)
    if case == "doubled":
        assert f"{len(raw)} bytes follow its footer" in str(err.value)
    with pytest.raises(TraceError, match="corrupt MCAP file"):  # the summary read alone (best_trace's)
        read_metadata(path)
    result = runner.invoke(app, ["replay", str(path)])
    assert result.exit_code == 2, result.output
    assert result.output.startswith(f"error: {path}: corrupt MCAP file: ") and result.output.count("\n") == 1
    assert expected in result.output and "Traceback" not in result.output
    assert isinstance(result.exception, SystemExit)


def _patch_attachment_double(trace_path: Path, frame: int, column: str, value: float) -> bytes:
    """The trace's bytes with one double of the data attachment replaced; (fix_crc) see below."""
    raw = bytearray(trace_path.read_bytes())
    tr = read_trace(trace_path)
    at = raw.find(tr.data.astype("<f8").tobytes())
    assert at > 0
    offset = at + 8 * (frame * len(COLUMNS) + COLUMN_INDEX[column])
    assert raw[offset: offset + 8] == struct.pack("<d", tr.data[frame, COLUMN_INDEX[column]])
    raw[offset: offset + 8] = struct.pack("<d", value)
    return bytes(raw)


def _fix_data_section_crc(raw: bytes) -> bytes:
    """Recompute the DataEnd checksum (the record just before the summary) over the data section."""
    footer = raw[-8 - 20: -8]  # footer fields: summary_start, summary_offset_start (u64), summary_crc (u32)
    summary_start = struct.unpack("<Q", footer[:8])[0]
    data_end = summary_start - 13  # DataEnd: opcode (1), length (8), data_section_crc (4)
    assert raw[data_end] == 0x0F
    crc = zlib.crc32(raw[:data_end])
    return raw[: summary_start - 4] + struct.pack("<I", crc) + raw[summary_start:]


def test_an_edited_format_2_trace_is_caught_by_its_checksum_or_by_the_channels(tmp_path):
    """Format 2 held the data twice: the attachment must agree with the channels bit for bit."""
    edited = _patch_attachment_double(FORMAT2_TRACE, 30, "d_deg", 9.0)
    path = tmp_path / "edited.mcap"
    path.write_bytes(edited)
    with pytest.raises(TraceError, match="checksum does not match"):
        read_trace(path)
    # With the checksum made to match, the channels still hold the flown value: inconsistent trace.
    path.write_bytes(_fix_data_section_crc(edited))
    with pytest.raises(TraceError, match=r"inconsistent trace: at frame 30, column d_deg .* attachment 9\.0"):
        read_trace(path)
    result = runner.invoke(app, ["replay", str(path)])
    assert result.exit_code == 2 and "inconsistent trace" in result.output and "Traceback" not in result.output


# -- review in Rerun -------------------------------------------------------------------------


def test_view_save_writes_an_rrd_that_rerun_verifies(bangbang_trace, tmp_path):
    out = tmp_path / "review.rrd"
    result = runner.invoke(app, ["view", str(bangbang_trace), "--save", str(out)])
    assert result.exit_code == 0, result.output
    assert out.is_file() and sorted(p.name for p in tmp_path.iterdir()) == ["review.rrd"]
    rerun = _rerun_cli()
    verified = subprocess.run([rerun, "rrd", "verify", str(out)], capture_output=True, text=True, timeout=60)
    assert verified.returncode == 0, verified.stderr
    printed = subprocess.run([rerun, "rrd", "print", "-vvv", str(out)], capture_output=True, text=True,
                             timeout=60, check=True).stdout
    for entity in ("/lanes/order/com", "/lanes/order/mon", "/monitor/d", "/monitor/threshold",
                   "/adversary/u/adversary", "/adversary/delay/mon_delay", "/aircraft/height/h_agl_ft",
                   "/aircraft/vertical_speed/hdot_fps", "/aircraft/pitch/theta", "/lanes/mode/com", "/lanes/mode/mon",
                   "/world/aircraft", "/world/path", "/events", "/lanes/integrator/com", "/lanes/integrator/mon",
                   "/monitor_count/count", "/aircraft/pitch_rate/q", "/aircraft/wow/main", "/monitor/trip"):
        assert f"- {entity} -" in printed, entity
    for view_name in ("δq_COM and δq_MON", "threshold, deg", "Δt: MON sampling delay", "lane modes",
                      "flight path and pose", "pitch θ", "events", "lane integrators", "monitor count",
                      "pitch rate q", "main-gear weight on wheels"):
        assert view_name in printed, view_name


def _rrd(path: Path) -> tuple[dict[str, dict[str, list]], dict[str, dict[str, list]], list[dict[str, list]]]:
    """An .rrd read back with rerun's chunk reader: (temporal columns per entity, time-sorted, with
    ``sim_time`` in ns; static columns per entity; the blueprint's views: class, name, origin, contents)."""
    import pyarrow as pa
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    temporal: dict[str, dict[str, list]] = {}
    static: dict[str, dict[str, list]] = {}
    for chunk in reader.stream():
        batch = chunk.to_record_batch()
        cols = {f.name: (batch.column(i).cast(pa.int64()) if f.name == "sim_time" else batch.column(i)).to_pylist()
                for i, f in enumerate(batch.schema) if f.name != "rerun.controls.RowId"}
        into = (static if chunk.is_static else temporal).setdefault(chunk.entity_path, {})
        for name, values in cols.items():
            into.setdefault(name, []).extend(values)
    for cols in temporal.values():
        order = np.argsort(cols["sim_time"], kind="stable")
        for name in cols:
            cols[name] = [cols[name][i] for i in order]
    (blueprint,) = reader.blueprints()
    views: dict[str, dict[str, list]] = {}
    for chunk in reader.stream(store=blueprint):
        if not chunk.entity_path.startswith("/view/"):
            continue
        batch = chunk.to_record_batch()
        view = views.setdefault(chunk.entity_path.split("/")[2], {})
        for i, f in enumerate(batch.schema):
            if f.name.startswith(("ViewBlueprint:", "ViewContents:", "TimeAxis:")):
                view[f.name.split(":")[1]] = batch.column(i).to_pylist()[-1]
    return temporal, static, list(views.values())


def test_the_rerun_blueprint_shows_integrators_count_q_weight_on_wheels_and_marks_the_trip(bangbang_trace, tmp_path):
    """What the viewer gets, read back from the .rrd: the new plots hold the trace's columns bit for
    bit, every time plot has a red cross at the trip frame on its first series, and the blueprint
    lays them out (views by class, name, origin and contents)."""
    from ast_toolkit.traces.view import TIME_PLOTS, save_rrd

    tr = read_trace(bangbang_trace)
    temporal, static, views = _rrd(save_rrd(tr, tmp_path / "bangbang.rrd"))
    t_ns = [round(t * 1e9) for t in tr["t_s"]]
    for entity, column in (("/lanes/integrator/com", "com_integrator_deg"), ("/lanes/integrator/mon", "mon_integrator_deg"),
                           ("/monitor_count/count", "monitor_count"), ("/aircraft/pitch_rate/q", "q_dps"),
                           ("/aircraft/pitch_rate/mon_q", "mon_q_dps"), ("/monitor/d", "d_deg")):
        assert temporal[entity]["sim_time"] == t_ns, entity
        assert np.array_equal(_bits(np.array(temporal[entity]["Scalars:scalars"]).ravel()), _bits(tr[column])), entity
    assert temporal["/monitor_count/confirm"]["Scalars:scalars"] == [[5.0]] * tr.frames  # confirm_frames
    assert static["/monitor_count/confirm"]["SeriesLines:names"] == [["trips at 5 frames"]]
    # The trip: frame 5 (t = 0.05 s), the monitor_trip event's time; count 5 = confirm_frames.
    (trip,) = [e for e in tr.events if e.kind == "monitor_trip"]
    assert trip.time_s == tr["t_s"][5] and tr["tripped"][4] == 0.0 and tr["tripped"][5] == 1.0
    first_series = {"/lanes/order": "/lanes/order/com", "/lanes/integrator": "/lanes/integrator/com",
                    "/monitor": "/monitor/d", "/monitor_count": "/monitor_count/count",
                    "/adversary/u": "/adversary/u/adversary", "/adversary/delay": "/adversary/delay/mon_delay",
                    "/aircraft/height": "/aircraft/height/h_agl_ft", "/aircraft/vertical_speed": "/aircraft/vertical_speed/hdot_fps",
                    "/aircraft/pitch": "/aircraft/pitch/theta", "/aircraft/pitch_rate": "/aircraft/pitch_rate/q"}
    assert sorted(first_series) == sorted(origin for origin, _ in TIME_PLOTS)
    for origin, series in first_series.items():
        marker = temporal[f"{origin}/trip"]
        assert marker["sim_time"] == [t_ns[5]], origin
        assert marker["Scalars:scalars"] == [temporal[series]["Scalars:scalars"][5]], origin
        assert static[f"{origin}/trip"]["SeriesPoints:markers"] == [[4]], origin  # MarkerShape.Cross
        assert static[f"{origin}/trip"]["SeriesPoints:names"] == [["monitor trip"]], origin
    assert temporal["/monitor_count/trip"]["Scalars:scalars"] == [[5.0]]
    assert temporal["/aircraft/wow/main"]["StateChange:state"] == [["AIR"]]  # 1,000 ft up, 6 frames

    by_origin = {v["space_origin"][0]: v for v in views}
    for origin, name in TIME_PLOTS:
        assert by_origin[origin]["class_identifier"] == ["TimeSeries"] and by_origin[origin]["display_name"] == [name]
        assert by_origin[origin]["query"] == ["$origin/**"]  # the trip marker, <origin>/trip, included
        (shown,) = by_origin[origin]["view_range"]  # the whole episode, and a margin: the trip is its last frame
        assert shown["start"] == 0 and shown["end"] > t_ns[-1] == t_ns[5], origin  # ns
    states = by_origin["/"]
    assert states["class_identifier"] == ["StateTimeline"]
    assert states["query"] == ["/lanes/mode/**", "/aircraft/wow/**"]
    assert "lane integrators" in by_origin["/lanes/integrator"]["display_name"][0]


def test_the_weight_on_wheels_timeline_follows_the_main_gear_and_no_trip_no_marker(nominal, scenario, tmp_path):
    from ast_toolkit.traces.view import save_rrd

    path = write_trace(tmp_path / "nominal.mcap", nominal, scenario, NOMINAL, seed=0)
    temporal, _, _ = _rrd(save_rrd(read_trace(path), tmp_path / "nominal.rrd"))
    wow = nominal["main_wow"]
    changes = np.flatnonzero(np.r_[True, wow[1:] != wow[:-1]])
    assert len(changes) >= 2 and wow[0] == 0.0  # in the air, then on the ground (bounces: more changes)
    assert temporal["/aircraft/wow/main"]["sim_time"] == [round(nominal["t_s"][k] * 1e9) for k in changes]
    assert temporal["/aircraft/wow/main"]["StateChange:state"] == [["GROUND" if wow[k] else "AIR"] for k in changes]
    assert not nominal["tripped"].any() and not [e for e in temporal if e.endswith("/trip")]


def test_view_of_a_run_folder_picks_the_failure_or_saves_all(integrator_trace, scenario, tmp_path):
    run = tmp_path / "run"
    (run / "traces").mkdir(parents=True)
    shutil.copy(integrator_trace, run / "traces" / "b_trip.mcap")
    calm = rollout(NOMINAL, scenario.with_updates({"episode.max_time_s": 0.5}), 0)
    write_trace(run / "traces" / "a_calm.mcap", calm, scenario, NOMINAL, seed=0)

    result = runner.invoke(app, ["view", str(run), "--save", str(tmp_path / "best.rrd")])
    assert result.exit_code == 0, result.output
    assert "b_trip.mcap ->" in result.output and "a_calm" not in result.output

    result = runner.invoke(app, ["view", str(run), "--all", "--save", str(tmp_path / "all")])
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in (tmp_path / "all").iterdir()) == ["a_calm.rrd", "b_trip.rrd"]


@pytest.mark.parametrize("case, expected", [
    ("missing", "no such trace file or run folder"),
    ("empty_run", "no *.mcap trace"),
    ("bad_trace", "not an MCAP file"),
])
def test_view_of_something_that_is_not_a_trace_exit_2(case, expected, tmp_path):
    target = tmp_path / "run"
    if case == "empty_run":
        (target / "traces").mkdir(parents=True)
    elif case == "bad_trace":
        (target / "traces").mkdir(parents=True)
        (target / "traces" / "x.mcap").write_bytes(b"not an mcap file at all")
    result = runner.invoke(app, ["view", str(target), "--save", str(tmp_path / "out.rrd")])
    assert result.exit_code == 2, result.output
    assert expected in result.output.replace("\n", "")
    assert "Traceback" not in result.output
    assert not (tmp_path / "out.rrd").exists()


def test_help_of_the_trace_commands():
    for args in (["replay", "--help"], ["view", "--help"]):
        result = runner.invoke(app, args)
        assert result.exit_code == 0, args
        assert "Usage" in result.output


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the display check is Linux's")
def test_view_without_a_display_says_how_to_save_instead_exit_2(bangbang_trace):
    result = runner.invoke(app, ["view", str(bangbang_trace)], env={"DISPLAY": None, "WAYLAND_DISPLAY": None})
    assert result.exit_code == 2, result.output
    assert "no display" in result.output and "--save" in result.output
    assert "Traceback" not in result.output


def test_bench_trace_prints_size_and_times():
    result = runner.invoke(app, ["bench", "trace", "--attack", "bangbang", "--repeats", "1"])
    assert result.exit_code == 0, result.output
    assert "6 frames" in result.output and "bytes per frame" in result.output
    assert "of the rollout" in result.output and "read:" in result.output
