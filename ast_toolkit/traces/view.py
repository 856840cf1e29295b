"""Review traces in Rerun: one recording per trace, logged column-wise, with a blueprint.

Everything is logged with :func:`rerun.RecordingStream.send_columns` on one ``sim_time`` timeline
(a duration, simulated seconds from the episode start); logging frame by frame is two orders of
magnitude slower. The blueprint (:func:`trace_blueprint`) shows:

* δq_COM and δq_MON, the lanes' elevator orders (deg), in one plot;
* both lanes' integrators (deg), in one plot;
* d = |δq_COM - δq_MON| with the monitor threshold (deg);
* the monitor's count of consecutive frames with d above the threshold, with the count at which
  it trips (``monitor.confirm_frames``);
* the adversary's u (deg/s, with the command the lanes sampled) and Δt, the MON delay (ms);
* height above ground (ft; the centre of gravity's, and the main gears' radio altitude) and
  vertical speed (ft/s); pitch θ (deg) and pitch rate q (deg/s, the true one and MON's sample);
* both lanes' modes and the main gear's weight on wheels as a state timeline;
* the 3D flight path (x = distance flown, ft; z = height, ft) with the aircraft's pose, its
  position and pitch attitude, frame by frame;
* the events as a text log.

Every time plot of a trace whose monitor tripped marks the trip: a red cross on the plot's first
series at the trip frame (the first with ``tripped`` set), on a ``trip`` entity of its own.

Entity paths: ``/lanes/order/{com,mon}``, ``/lanes/integrator/{com,mon}``,
``/monitor/{d,threshold}``, ``/monitor_count/{count,confirm}``, ``/adversary/u/...``,
``/adversary/delay/mon_delay``, ``/aircraft/height/...``, ``/aircraft/vertical_speed/hdot_fps``,
``/aircraft/pitch/theta``, ``/aircraft/pitch_rate/{q,mon_q}``, ``/lanes/mode/{com,mon}``,
``/aircraft/wow/main``, ``/world/...``, ``/events``; the trip markers ``<plot origin>/trip``
(e.g. ``/monitor/trip``). Every other signal a lane's law exposes (the built-in law's flare bias,
flare time and debounce counts; an FMU's outputs) is a series ``/lanes/signals/{com,mon}/<name>``,
outside the blueprint's views (the viewer's entity tree has them).
"""

from __future__ import annotations

import math
import re
import shutil
import sys
import uuid
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from ast_toolkit.contract import ORACLES, REQUIREMENT_EVENT, Mode
from ast_toolkit.fileio import atomic_path
from ast_toolkit.traces.container import read_metadata
from ast_toolkit.traces.record import Trace, TraceError, event_text

APPLICATION_ID = "ast_toolkit"
TIMELINE = "sim_time"

_COM_COLOR = (31, 119, 180)
_MON_COLOR = (255, 127, 14)
_THRESHOLD_COLOR = (214, 39, 40)
_MODE_COLORS = {Mode.FLIGHT: (44, 160, 44), Mode.FLARE: (255, 187, 51), Mode.GROUND: (140, 86, 75)}
#: Main-gear weight on wheels: state name, label, colour, for main_wow 0 and 1.
_WOW_STATES = (("AIR", "main gear in the air", (135, 206, 235)), ("GROUND", "main gear on the ground", (140, 86, 75)))
#: The time plots: origin, view name (each gets a trip marker, ``<origin>/trip``).
TIME_PLOTS: tuple[tuple[str, str], ...] = (
    ("/lanes/order", "δq_COM and δq_MON: lane orders, deg"),
    ("/lanes/integrator", "∫ COM and ∫ MON: lane integrators, deg"),
    ("/monitor", "d = |δq_COM − δq_MON| and threshold, deg"),
    ("/monitor_count", "monitor count: consecutive frames with d above the threshold"),
    ("/adversary/u", "u: pitch-rate set-point, deg/s"),
    ("/adversary/delay", "Δt: MON sampling delay, ms"),
    ("/aircraft/height", "height above ground, ft"),
    ("/aircraft/vertical_speed", "vertical speed, ft/s"),
    ("/aircraft/pitch", "pitch θ, deg"),
    ("/aircraft/pitch_rate", "pitch rate q, deg/s"),
)
_TRIP_COLOR = (214, 39, 40)
#: A320 outline for the 3D pose, ft: fuselage, wing, fin (centre, half size) in body axes (x nose).
_BODY = (((0.0, 0.0, 0.0), (61.5, 6.5, 6.5)), ((2.0, 0.0, -2.0), (7.0, 55.9, 1.0)),
         ((-52.0, 0.0, 14.0), (7.0, 0.8, 10.0)))


def trace_blueprint(trace: Trace) -> rrb.Blueprint:
    """The layout of one trace's recording (entity paths as in the module docstring).

    Every time plot first shows the whole episode (Rerun's default is a window around the time
    cursor), and 2 % more: a trip that stops the episode is its last frame, and its marker would be
    cut in half at the plot's edge. The 3D view starts framing the whole flight path (zoom in on the
    aircraft for its pitch).
    """
    t_s = trace["t_s"]
    end_s = float(t_s[-1]) if t_s.size else 1.0
    whole = rr.TimeRange(start=rr.TimeRangeBoundary.absolute(seconds=0.0),
                         end=rr.TimeRangeBoundary.absolute(seconds=end_s * 1.02 + 0.01))

    names = dict(TIME_PLOTS)

    def plot(origin: str) -> rrb.TimeSeriesView:
        return rrb.TimeSeriesView(origin=origin, name=names[origin], axis_x=rrb.TimeAxis(view_range=whole))

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                plot("/lanes/order"),
                plot("/lanes/integrator"),
                plot("/monitor"),
                plot("/monitor_count"),
                rrb.Horizontal(plot("/adversary/u"), plot("/adversary/delay")),
                rrb.StateTimelineView(origin="/", contents=["/lanes/mode/**", "/aircraft/wow/**"],
                                      name="lane modes and main-gear weight on wheels",
                                      time_view=rrb.TimeAxis(view_range=whole)),
                row_shares=[2, 2, 2, 2, 2, 3],
            ),
            rrb.Vertical(
                rrb.Spatial3DView(origin="/world", name="flight path and pose (x: distance flown, z: height, ft)"),
                rrb.Horizontal(plot("/aircraft/height"), plot("/aircraft/vertical_speed")),
                rrb.Horizontal(plot("/aircraft/pitch"), plot("/aircraft/pitch_rate")),
                rrb.TextLogView(origin="/events", name="events"),
                row_shares=[3, 2, 2, 2],
            ),
            column_shares=[1, 1],
        ),
        collapse_panels=False,
    )


def trip_frame(trace: Trace) -> int | None:
    """The frame the monitor tripped at (the first with ``tripped`` set), or None."""
    tripped = np.flatnonzero(trace["tripped"] != 0.0)
    return int(tripped[0]) if tripped.size else None


def _style(rec: rr.RecordingStream, path: str, name: str, color: tuple[int, int, int], width: float = 1.5) -> None:
    rec.log(path, rr.SeriesLines(colors=[color], names=[name], widths=[width]), static=True)


def log_trace(trace: Trace, rec: rr.RecordingStream) -> None:
    """Log one trace to ``rec`` column-wise (see the module docstring for what goes where)."""
    t_s = trace["t_s"]
    time = [rr.TimeColumn(TIMELINE, duration=t_s)]

    def series(path: str, values: np.ndarray, name: str, color: tuple[int, int, int], width: float = 1.5) -> None:
        _style(rec, path, name, color, width)
        rec.send_columns(path, indexes=time, columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=np.float64)))

    rec.send_recording_name(trace.path.stem)
    for key, values in sorted(trace.signals.items()):  # the lanes' other exposed signals
        lane, _, name = key.partition(".")
        if name not in ("mode", "integrator_deg"):
            series(f"/lanes/signals/{lane}/{re.sub(r'[^A-Za-z0-9_]', '_', name)}", values, f"{lane.upper()} {name}",
                   _COM_COLOR if lane == "com" else _MON_COLOR)
    summary = trace.summary
    rec.send_property("trace", rr.AnyValues(
        file=str(trace.path), seed=trace.seed, attacker=trace.attacker,
        policy_kind=str(trace.policy_spec.get("kind", "")), scenario=trace.scenario.name,
        end_reason=str(summary.get("end_reason", "")), max_d_deg=float(summary.get("max_d_deg", 0.0)),
        toolkit_version=trace.toolkit_version, jsbsim_version=trace.jsbsim_version,
    ))

    series("/lanes/order/com", trace["com_order_deg"], "δq_COM", _COM_COLOR)
    series("/lanes/order/mon", trace["mon_order_deg"], "δq_MON", _MON_COLOR)
    series("/lanes/integrator/com", trace["com_integrator_deg"], "∫ COM", _COM_COLOR)
    series("/lanes/integrator/mon", trace["mon_integrator_deg"], "∫ MON", _MON_COLOR)
    threshold = trace.scenario.monitor.threshold_deg
    series("/monitor/d", trace["d_deg"], "d", (148, 103, 189), 2.0)
    series("/monitor/threshold", np.full_like(t_s, threshold), f"threshold {threshold:g} deg", _THRESHOLD_COLOR, 1.0)
    confirm = trace.scenario.monitor.confirm_frames
    series("/monitor_count/count", trace["monitor_count"], "count", (148, 103, 189), 2.0)
    series("/monitor_count/confirm", np.full_like(t_s, float(confirm)), f"trips at {confirm} frames",
           _THRESHOLD_COLOR, 1.0)
    series("/adversary/u/adversary", trace["u_adv_dps"], "u (adversary)", (23, 190, 207))
    series("/adversary/u/command", trace["u_cmd_dps"], "u_cmd (operator + adversary)", (127, 127, 127), 1.0)
    series("/adversary/delay/mon_delay", trace["delay_s"] * 1000.0, "Δt", (188, 189, 34))
    series("/aircraft/height/h_agl_ft", trace["h_agl_ft"], "h (centre of gravity)", (31, 119, 180))
    series("/aircraft/height/ra_ft", trace["ra_ft"], "radio altitude (main gears)", (127, 127, 127), 1.0)
    series("/aircraft/vertical_speed/hdot_fps", trace["hdot_fps"], "vertical speed", (214, 39, 40))
    series("/aircraft/pitch/theta", trace["theta_deg"], "θ", (44, 160, 44))
    series("/aircraft/pitch_rate/q", trace["q_dps"], "q", (44, 160, 44))
    series("/aircraft/pitch_rate/mon_q", trace["mon_q_dps"], "q sampled by MON (Δt late)", _MON_COLOR, 1.0)

    k = trip_frame(trace)
    if k is not None:  # a cross on each time plot's first series, at the trip frame
        for origin, value in _trip_values(trace, k).items():
            path = f"{origin}/trip"
            rec.log(path, rr.SeriesPoints(colors=[_TRIP_COLOR], markers=["cross"], names=["monitor trip"],
                                          marker_sizes=[10.0]), static=True)
            rec.send_columns(path, indexes=[rr.TimeColumn(TIMELINE, duration=t_s[k:k + 1])],
                             columns=rr.Scalars.columns(scalars=[value]))

    rec.log("/aircraft/wow/main", rr.StateConfiguration(
        values=[v for v, _, _ in _WOW_STATES], labels=[lab for _, lab, _ in _WOW_STATES],
        colors=[c for _, _, c in _WOW_STATES],
    ), static=True)
    wow = (trace["main_wow"] != 0.0).astype(np.int64)
    if wow.size:
        change = np.flatnonzero(np.r_[True, wow[1:] != wow[:-1]])
        rec.send_columns(
            "/aircraft/wow/main", indexes=[rr.TimeColumn(TIMELINE, duration=t_s[change])],
            columns=rr.StateChange.columns(state=[_WOW_STATES[w][0] for w in wow[change]]),
        )

    modes = [m.name for m in Mode]
    for lane in ("com", "mon"):
        path = f"/lanes/mode/{lane}"
        rec.log(path, rr.StateConfiguration(
            values=modes, labels=[f"{lane.upper()} {m}" for m in modes],
            colors=[_MODE_COLORS[m] for m in Mode],
        ), static=True)
        mode = trace[f"{lane}_mode"]
        if mode.size and not np.isnan(mode).any():  # a lane law that does not expose its mode has no timeline
            change = np.flatnonzero(np.r_[True, mode[1:] != mode[:-1]])
            rec.send_columns(
                path, indexes=[rr.TimeColumn(TIMELINE, duration=t_s[change])],
                columns=rr.StateChange.columns(state=[Mode(int(m)).name for m in mode[change]]),
            )

    rec.log("/world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    position = np.column_stack([trace["dist_ft"], np.zeros_like(t_s), trace["h_agl_ft"]])
    if position.size:
        rec.log("/world/path", rr.LineStrips3D([position], colors=[(31, 119, 180)], radii=[rr.components.Radius.ui_points(1.5)]), static=True)
        x0, x1 = float(position[:, 0].min()) - 500.0, float(position[:, 0].max()) + 500.0
        rec.log("/world/ground", rr.Boxes3D(
            centers=[[(x0 + x1) / 2, 0.0, -0.5]], half_sizes=[[(x1 - x0) / 2, 75.0, 0.5]],
            colors=[(90, 90, 90)], fill_mode="Solid",
        ), static=True)
        # Pitch theta nose-up about the body y axis: a rotation of -theta about +y (x forward, z up).
        half = -np.radians(trace["theta_deg"]) / 2.0
        quaternion = np.column_stack([np.zeros_like(half), np.sin(half), np.zeros_like(half), np.cos(half)])
        rec.send_columns(
            "/world/aircraft", indexes=time,
            columns=rr.Transform3D.columns(translation=position, quaternion=quaternion),
        )
        rec.log("/world/aircraft/body", rr.Boxes3D(
            centers=[c for c, _ in _BODY], half_sizes=[h for _, h in _BODY], colors=[(200, 200, 210)],
            fill_mode="Solid",
        ), static=True)

    if trace.events:
        levels = [
            rr.TextLogLevel.ERROR if ev.kind == "sim_fault"
            else rr.TextLogLevel.WARN if ev.kind in ORACLES or ev.kind == REQUIREMENT_EVENT else rr.TextLogLevel.INFO
            for ev in trace.events
        ]
        rec.send_columns(
            "/events", indexes=[rr.TimeColumn(TIMELINE, duration=[ev.time_s for ev in trace.events])],
            columns=rr.TextLog.columns(text=[event_text(ev) for ev in trace.events], level=levels),
        )


def _trip_values(trace: Trace, k: int) -> dict[str, float]:
    """Per time plot (origin), the value its trip marker sits at: its first series' at frame ``k``."""
    return {
        "/lanes/order": trace["com_order_deg"][k],
        "/lanes/integrator": trace["com_integrator_deg"][k],
        "/monitor": trace["d_deg"][k],
        "/monitor_count": trace["monitor_count"][k],
        "/adversary/u": trace["u_adv_dps"][k],
        "/adversary/delay": trace["delay_s"][k] * 1000.0,
        "/aircraft/height": trace["h_agl_ft"][k],
        "/aircraft/vertical_speed": trace["hdot_fps"][k],
        "/aircraft/pitch": trace["theta_deg"][k],
        "/aircraft/pitch_rate": trace["q_dps"][k],
    }


def _recording(trace: Trace) -> rr.RecordingStream:
    rec_id = uuid.uuid5(uuid.NAMESPACE_URL, str(trace.path.resolve()))
    return rr.RecordingStream(APPLICATION_ID, recording_id=rec_id)


def save_rrd(trace: Trace, out: str | Path) -> Path:
    """Write one trace as a Rerun ``.rrd`` file with its blueprint, atomically; no viewer.

    Returns:
        The path written.
    """
    out = Path(out)
    rec = _recording(trace)
    with atomic_path(out) as tmp:
        rec.save(tmp, default_blueprint=trace_blueprint(trace))
        log_trace(trace, rec)
        rec.flush()
        rec.disconnect()
    return out


def viewer_executable() -> str | None:
    """The ``rerun`` executable installed with rerun-sdk beside this Python, else the one on PATH."""
    beside = Path(sys.executable).with_name("rerun")
    return str(beside) if beside.exists() else shutil.which("rerun")


def spawn_viewer(traces: list[Trace]) -> None:
    """Open the Rerun viewer (spawned, or the one already running) with one recording per trace.

    Raises:
        RuntimeError: the viewer could not be started (no ``rerun`` executable, no display).
    """
    executable = viewer_executable()
    for trace in traces:
        rec = _recording(trace)
        rr.spawn(executable_path=executable, default_blueprint=trace_blueprint(trace), recording=rec)
        log_trace(trace, rec)
        rec.flush()


def find_traces(path: str | Path) -> list[Path]:
    """The trace files ``path`` names: itself if a file, else ``*.mcap`` in ``path/traces`` (a run
    folder) or in ``path`` itself (a traces folder), sorted by name.

    Raises:
        TraceError: nothing at ``path``, or a folder with no trace.
    """
    path = Path(path)
    if path.is_file():
        return [path]
    if not path.exists():
        raise TraceError(f"{path}: no such trace file or run folder")
    folder = path / "traces" if (path / "traces").is_dir() else path
    found = sorted(folder.glob("*.mcap"))
    if not found:
        raise TraceError(f"{path}: no *.mcap trace in {folder}")
    return found


def best_trace(paths: list[Path]) -> Path:
    """The trace to review first: failures before non-failures, then the largest max d.

    Reads only each file's metadata record.
    """
    def key(p: Path) -> tuple[bool, float]:
        meta = read_metadata(p)
        try:
            max_d = float(meta.get("max_d_deg", "nan"))
        except ValueError:
            max_d = math.nan
        return bool(meta.get("failures")), max_d if math.isfinite(max_d) else -math.inf

    return max(paths, key=key)
