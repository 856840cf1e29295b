"""Root-cause attribution of a monitor trip, by counterfactual replay of the MON lane.

The lanes (:mod:`ast_toolkit.lanes`) are deterministic functions of what they sampled, their
parameters and their state, and MON's order never drives the aircraft (COM's does). So MON's lane
can be re-run offline, from an episode's recorded columns and its scenario alone, with one of COM's
factors put in place of its own, and the aircraft would have flown exactly the same: every
counterfactual here is exact, not a model. Pure Python and numpy; no simulator.

Method (:func:`attribute`):

1. **Replay check.** Both lanes are re-run from frame 0 on their recorded samples
   (``com_u_dps, com_q_dps, com_ra_ft, com_strut_ft`` and the ``mon_*`` ones) with
   ``scenario.fcc.lane_params("com"/"mon")``; up to the trip they must reproduce the recorded
   orders, integrators and modes bit for bit, or :class:`ReplayMismatch` is raised (the episode does
   not belong to this scenario, or a column was altered). The trim elevator that starts both lanes is
   not recorded: frame 0's recorded integrator and order carry it and seed the replay (the hidden
   state of frame 0, its mode, debounce counters and flare bias, does not depend on the trim and is
   replayed); frames 1 to the trip are checked.
2. **The window** W of the trip at frame k: the ``max(air_debounce_frames) + confirm_frames``
   frames up to k (the window the ``trip_*`` facts read), extended back to the first frame of a run
   of frames in which the lanes' modes differ when such a run reaches into it (a mode mismatch that
   began earlier is part of this trip's story: its washout opened the gap). W starts at frame 1 at
   the earliest. Its d is D = sum of d over W, deg.
3. **Counterfactuals.** MON is re-run over W from its replayed state at W's start with one factor
   of COM's in place of its own; d' = |order_COM - order_MON'| and the factor's **share** is
   ``clip(1 - sum_W d' / D, 0, 1)``, the fraction of d it removes. The factors (their keys are
   stable; the benchmark reads them):

   * ``sample:u``: COM's set-point samples over W; ``sample:q``: COM's pitch-rate samples;
     ``sample:wow``: COM's radio-altitude and strut samples (what drives the modes);
   * ``state:integrator``: COM's integrator at W's start;
   * ``modes``: COM's mode sequence forced on MON over W, starting from COM's mode, flare bias,
     flare time and debounce counters before W, with the mode changes' own resets (flare time at
     FLARE entry, bias at FLARE exit), so bias and time are those of the forced sequence;
   * ``param:<name>``: for each :class:`~ast_toolkit.scenario.LaneParams` field whose COM and MON
     values differ, COM's value in MON's parameters, **from frame 0** over the whole episode. A
     parameter is a root cause: it acted on every frame, and what it did before W (an integrator
     that wound differently, a mode it changed earlier) is in MON's state at W's start; substituting
     it only over W would leave those consequences in place and credit them to ``state:*`` or
     ``modes``. Samples, modes and state, by contrast, are the trip's proximate factors: over W.
4. **Ranking.** By share, with one rule for near ties: factors in causal order, parameters (root
   causes, fixed before the flight) before samples (the episode's inputs) before modes (a function
   of the wow samples and the parameters) before the integrator state (a function of everything
   before W); the **top cause** is the causally earliest factor whose share is within
   :data:`TIE_SHARE` of the largest. So a planted parameter difference, which removes all of d,
   ranks before the modes or the integrator gap it produced, which remove as much.

The mechanism is the top cause's: ``sample:u``/``sample:q`` -> ``high-frequency input`` (sampling
skew on the proportional path); ``state:integrator`` -> ``integrator drift``; ``modes``/``sample:wow``
-> ``landing bounce / mode mismatch``; ``param:X`` -> ``dissimilar lanes: X`` (no lane
blamed: either lane's value may be the defect, and the cause text gives both); a top share
below :data:`MIN_SHARE` -> ``other``.

**A lane law other than the built-in one** (a plug-in or an FMU) is replayed through the lane-law
contract alone: :mod:`ast_toolkit.measures.law_attribution`, which :func:`attribute` picks by the
scenario's lanes. The causes, their ranking and the mechanisms are :mod:`ast_toolkit.measures.causes`.

Cost: the replay is 2 x (trip frame) lane steps and each parameter factor one more MON replay up
to the trip; the counterfactuals over W are a few dozen steps each. Measured (best of 7, on 2
shared cores): 29 ms for a trip at 73.7 s (7,369 frames), 35 ms with one parameter factor, 2 ms for
a trip at 4.4 s.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np

from ast_toolkit.contract import Mode
from ast_toolkit.lanes import Lane
from ast_toolkit.measures.causes import (  # noqa: F401 - the attribution's names, importable from here
    BOUNCE,
    DISSIMILAR,
    FACTORS,
    HIGH_FREQUENCY,
    INTEGRATOR,
    LAW_FACTORS,
    MIN_SHARE,
    OTHER,
    SAMPLES,
    TEXT_CAUSES,
    TIE_SHARE,
    Attribution,
    Cause,
    ReplayMismatch,
    finish,
    fmt,
    mechanism_of,
    pct,
    rank,
    trip_window,
)
from ast_toolkit.measures.law_attribution import attribute_laws, factors_available  # noqa: F401
from ast_toolkit.scenario import LaneParams, Scenario


class LaneState(NamedTuple):
    """A lane's state between two frames (the :class:`~ast_toolkit.lanes.Lane` attributes of these
    names): mode, integrator (deg), last order (deg), flare bias (deg), flare time (s), and the
    frames with and without weight on wheels."""

    mode: Mode
    integrator_deg: float
    order_deg: float
    bias_deg: float
    flare_time_s: float
    wow_frames: int
    air_frames: int


# -- lanes ------------------------------------------------------------------------------------------


def _snapshot(lane: Lane) -> LaneState:
    return LaneState(*(getattr(lane, n) for n in LaneState._fields))


def _lane(params: LaneParams, frame_s: float, state: LaneState) -> Lane:
    lane = Lane(params, frame_s)
    for name, value in state._asdict().items():
        setattr(lane, name, value)
    return lane


def _trim_estimate(col: dict[str, list], name: str, params: LaneParams, frame_s: float) -> float:
    """The trim elevator (deg) that started a lane, from its frame-0 record, to rounding: the
    integrator before frame 0 is minus the trim."""
    i1 = col[f"{name}_integrator_deg"][0]
    e0 = col[f"{name}_u_dps"][0] - col[f"{name}_q_dps"][0]
    mode = int(col[f"{name}_mode"][0])
    if mode == Mode.GROUND:
        return -i1 / float(np.exp(-frame_s / params.ground_washout_s))
    ki = params.ki_flare if mode == Mode.FLARE else params.ki
    return -(i1 - ki * frame_s * e0)


def _replay(col: dict[str, list], arrays: dict[str, np.ndarray], name: str, params: LaneParams, frame_s: float, last: int,
            keep: int) -> tuple[list[float], LaneState]:
    """Re-run one lane over frames 0..last on its samples, checking each frame against the record.

    Returns its orders (frames 0..last) and its state after frame ``keep - 1``."""
    u, q, ra, st = (col[f"{name}_{s}"] for s in SAMPLES)
    rec_order, rec_int = arrays[f"{name}_order_deg"], arrays[f"{name}_integrator_deg"]
    rec_mode = arrays[f"{name}_mode"]
    lane = Lane(params, frame_s)
    lane.reset(_trim_estimate(col, name, params, frame_s))
    step = lane.step
    step(u[0], q[0], ra[0], st[0])
    lane.integrator_deg, lane.order_deg = rec_int[0], rec_order[0]  # the trim's frame seeds the replay
    orders, integrators, modes = [rec_order[0]], [rec_int[0]], [lane.mode]
    add_order, add_integrator, add_mode = orders.append, integrators.append, modes.append

    def run(frames: range) -> None:
        for k in frames:
            add_order(step(u[k], q[k], ra[k], st[k]))
            add_integrator(lane.integrator_deg)
            add_mode(lane.mode)

    run(range(1, min(keep, last + 1)))
    kept = _snapshot(lane)
    run(range(max(keep, 1), last + 1))
    bad = ((np.asarray(orders) != rec_order[: last + 1]) | (np.asarray(integrators) != rec_int[: last + 1])
           | (np.asarray(modes, dtype=float) != rec_mode[: last + 1]))
    if bad.any():
        k = int(np.argmax(bad))
        raise ReplayMismatch(
            f"{name.upper()} lane replayed on its recorded samples gives, at frame {k}, order {orders[k]!r} deg, "
            f"integrator {integrators[k]!r} deg, mode {Mode(modes[k]).name}; the episode records "
            f"{float(rec_order[k])!r}, {float(rec_int[k])!r}, {Mode(int(rec_mode[k])).name}: its columns do not "
            f"belong to this scenario's [fcc] lanes")
    return orders, kept


def _run(lane: Lane, u: Sequence[float], q: Sequence[float], ra: Sequence[float], st: Sequence[float],
         first: int, last: int) -> list[float]:
    step = lane.step
    return [step(u[k], q[k], ra[k], st[k]) for k in range(first, last + 1)]


# -- the attribution -----------------------------------------------------------------------------


def attribute(column: Callable[[str], np.ndarray], trip_time_s: float, scenario: Scenario,
              trim_elevator_deg: float | None = None) -> Attribution:
    """The causes of a monitor trip at ``trip_time_s`` (s), ranked by the share of d each removes.

    Args:
        column: ``column(name) -> (T,) array`` of the episode's data (an Episode's or a trace's
            ``__getitem__``), with the columns of :data:`ast_toolkit.contract.COLUMNS`.
        trip_time_s: the time of the monitor-trip event, s.
        scenario: the episode's scenario.
        trim_elevator_deg: the trim elevator the lanes started from (``Episode.trim_elevator_deg``);
            needed for a lane law other than the built-in one, whose replay starts from it.

    Raises:
        ReplayMismatch: the lanes re-run on their recorded samples do not give the recorded orders
            (or a law other than the built-in one, with no trim recorded).
    """
    fcc = scenario.fcc
    if not (fcc.com.builtin and fcc.mon.builtin):
        return attribute_laws(column, trip_time_s, scenario, trim_elevator_deg)
    frame_s = fcc.frame_s
    d = np.asarray(column("d_deg"), dtype=float)
    kt = min(int(round(trip_time_s / frame_s)), len(d) - 1)
    names = [f"{lane}_{f}" for lane in ("com", "mon") for f in (*SAMPLES, "mode", "integrator_deg", "order_deg")]
    arrays = {n: np.asarray(column(n), dtype=float)[: kt + 1] for n in names}
    col = {n: a.tolist() for n, a in arrays.items()}
    w0, w1 = trip_window(arrays["com_mode"], arrays["mon_mode"], kt, scenario)
    pc, pm = fcc.lane_params("com"), fcc.lane_params("mon")

    com_orders, com_state = _replay(col, arrays, "com", pc, frame_s, kt, w0)
    _, mon_state = _replay(col, arrays, "mon", pm, frame_s, kt, w0)
    com_w = np.array(com_orders[w0: w1 + 1])
    d_w = np.abs(com_w - np.asarray(col["mon_order_deg"][w0: w1 + 1]))
    total = float(d_w.sum())

    mon = {s: col[f"mon_{s}"] for s in SAMPLES}
    com = {s: col[f"com_{s}"] for s in SAMPLES}
    delay_ms = 1000.0 * float(np.mean(np.asarray(column("delay_s"), dtype=float)[w0: w1 + 1]))

    def share(orders: list[float]) -> float:
        if total <= 0.0:
            return 0.0
        return float(min(1.0, max(0.0, 1.0 - float(np.abs(com_w - np.asarray(orders)).sum()) / total)))

    def differing(*samples: str) -> int:
        return int(np.any([arrays[f"com_{s}"][w0: w1 + 1] != arrays[f"mon_{s}"][w0: w1 + 1] for s in samples],
                          axis=0).sum())

    def from_window(samples: dict[str, list], state: LaneState = mon_state, forced: list | None = None) -> list[float]:
        lane = _lane(pm, frame_s, state)
        if forced is None:
            return _run(lane, samples["u_dps"], samples["q_dps"], samples["ra_ft"], samples["strut_ft"], w0, w1)
        u, q, ra, st = (samples[s] for s in SAMPLES)
        out = []
        for i, k in enumerate(range(w0, w1 + 1)):
            lane.force_mode(forced[i])
            out.append(lane.step(u[k], q[k], ra[k], st[k]))
        return out

    causes: list[Cause] = []
    window_frames = w1 - w0 + 1
    for key, subs, what in (("sample:u", ("u_dps",), "set-point u"), ("sample:q", ("q_dps",), "pitch rate q"),
                            ("sample:wow", ("ra_ft", "strut_ft"), "radio altitude and strut")):
        s = share(from_window({**mon, **{x: com[x] for x in subs}}))
        causes.append(Cause(key, s, f"{what} sampled {delay_ms:.2g} ms apart: {pct(s)}", differing(*subs)))

    gap = com_state.integrator_deg - mon_state.integrator_deg
    s = share(from_window(mon, state=mon_state._replace(integrator_deg=com_state.integrator_deg)))
    causes.append(Cause("state:integrator", s, f"integrator gap {abs(gap):.2g} deg at the window's start: {pct(s)}",
                        window_frames))

    forced = [Mode(int(m)) for m in col["com_mode"][w0: w1 + 1]]
    # COM's mode, flare bias, flare time and counters before the window, MON's integrator and order:
    # the forced sequence then changes mode, and resets the bias and time, exactly where COM did.
    modes_state = com_state._replace(integrator_deg=mon_state.integrator_deg, order_deg=mon_state.order_deg)
    s = share(from_window(mon, state=modes_state, forced=forced))
    cm, mm = arrays["com_mode"][w0: w1 + 1], arrays["mon_mode"][w0: w1 + 1]
    diff = cm != mm
    if diff.any():
        pairs, counts = np.unique(np.stack([cm[diff], mm[diff]], axis=1), axis=0, return_counts=True)
        c_mode, m_mode = (Mode(int(x)).name for x in pairs[int(np.argmax(counts))])
        label = f"modes differ, COM {c_mode} and MON {m_mode}, {int(diff.sum())} frames: {pct(s)}"
    else:
        label = f"modes agree over the window: {pct(s)}"
    causes.append(Cause("modes", s, label, int(diff.sum())))

    for name in LaneParams.model_fields:
        cv, mv = getattr(pc, name), getattr(pm, name)
        if cv == mv:
            continue
        params = pm.model_copy(update={name: cv})
        lane = Lane(params, frame_s)
        lane.reset(_trim_estimate(col, "mon", pm, frame_s))
        orders = _run(lane, mon["u_dps"], mon["q_dps"], mon["ra_ft"], mon["strut_ft"], 0, w1)[w0:]
        s = share(orders)
        causes.append(Cause(f"param:{name}", s, f"MON {name} {fmt(mv)} vs COM {fmt(cv)}: {pct(s)}",
                            window_frames))
    return finish(causes, (w0, w1), total)
