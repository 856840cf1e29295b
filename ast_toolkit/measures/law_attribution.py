"""Root-cause attribution of a monitor trip for lanes behind the lane-law contract only.

A lane law other than the built-in one (a plug-in or an FMU, :mod:`ast_toolkit.lanelaw`) is
replayed through the contract alone (:func:`ast_toolkit.measures.attribution.attribute` picks the
method by the scenario's lanes; the window, the shares and the ranking are the built-in law's): both lanes are reset to the episode's trim elevator (``Episode.trim_elevator_deg``, recorded in the
trace) and re-run from frame 0 on their samples, their orders (and the mode and integrator they
expose) checked bit for bit; the counterfactuals re-run MON from frame 0 on its own samples up to
W and on the substituted ones over W. Which factors can be evaluated depends on what the laws can
do, and :attr:`Attribution.skipped` says why each of the others was not:

* ``sample:u``, ``sample:q``, ``sample:wow``: for any law;
* ``modes``: where MON can run a forced mode sequence (``force_mode``) and COM exposes its mode; MON
  keeps its own flare bias and time (it is forced to COM's modes, not given COM's state);
* ``state:lane`` (in place of ``state:integrator``): where both lanes run the same law and it
  snapshots and restores its state: MON restored to COM's whole state at W's start, the lanes'
  states having parted before the window (named ``integrator drift``);
* ``param:<name>``: where both lanes run the same law, for each declared parameter (a plug-in's
  validated table, an FMU's parameters) whose values differ.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ast_toolkit.contract import Mode
from ast_toolkit.lanelaw import LaneFault
from ast_toolkit.lanes import LawBuild, lane_laws
from ast_toolkit.measures.causes import (
    SAMPLES,
    Attribution,
    Cause,
    ReplayMismatch,
    finish,
    fmt,
    pct,
    trip_window,
)
from ast_toolkit.scenario import Scenario


def factors_available(scenario: Scenario) -> tuple[tuple[str, ...], dict[str, str]]:
    """The factors :func:`attribute` evaluates for the scenario's lanes, and each one it cannot with
    why (``param:*`` stands for the parameter factors).

    Raises:
        LawError: a lane's law cannot be built here.
    """
    fcc = scenario.fcc
    if fcc.com.builtin and fcc.mon.builtin:
        return ("sample:u", "sample:q", "sample:wow", "modes", "state:integrator", "param:*"), {}
    laws = lane_laws(scenario)
    com, mon = laws["com"], laws["mon"]
    skipped: dict[str, str] = {}
    if not mon.capabilities.get("force_mode"):
        skipped["modes"] = f"MON's law ({mon.identity.describe()}) cannot run a forced mode sequence"
    elif "mode" not in com.signals:
        skipped["modes"] = f"COM's law ({com.identity.describe()}) does not expose its mode"
    if not com.identity.same_law(mon.identity):
        skipped["state:lane"] = skipped["param:*"] = "the lanes run different laws"
    elif not mon.capabilities.get("snapshot"):
        skipped["state:lane"] = f"the law ({mon.identity.describe()}) cannot snapshot and restore its state"
    done = tuple(f for f in ("sample:u", "sample:q", "sample:wow", "modes", "state:lane", "param:*") if f not in skipped)
    return done, skipped



def attribute_laws(column: Callable[[str], np.ndarray], trip_time_s: float, scenario: Scenario,
                    trim: float | None) -> Attribution:
    """The attribution of a trip (as :func:`ast_toolkit.measures.attribution.attribute`) for lanes of
    which at least one is not the built-in law (module docstring)."""
    if trim is None:
        raise ReplayMismatch("the episode does not record the trim elevator its lanes started from: a lane law "
                             "other than the built-in one is replayed from it")
    laws = lane_laws(scenario)
    frame_s = scenario.fcc.frame_s
    d = np.asarray(column("d_deg"), dtype=float)
    kt = min(int(round(trip_time_s / frame_s)), len(d) - 1)
    names = [f"{lane}_{f}" for lane in ("com", "mon") for f in (*SAMPLES, "mode", "integrator_deg", "order_deg")]
    arrays = {n: np.asarray(column(n), dtype=float)[: kt + 1] for n in names}
    col = {n: a.tolist() for n, a in arrays.items()}
    w0, w1 = trip_window(arrays["com_mode"], arrays["mon_mode"], kt, scenario)
    samples = {lane: [col[f"{lane}_{s}"] for s in SAMPLES] for lane in ("com", "mon")}
    com_law, mon_law = laws["com"], laws["mon"]
    com_lane, mon_lane = com_law.create(), mon_law.create()

    def replay(build: LawBuild, lane: object, name: str) -> tuple[list[float], object]:
        """Re-run one lane over 0..kt, checking it; its snapshot before W (None if it cannot)."""
        lane.reset(trim)
        u, q, ra, st = samples[name]
        orders, modes, integrators = [], [], []
        snap = None
        for k in range(kt + 1):
            if k == w0 and build.capabilities.get("snapshot"):
                snap = lane.snapshot()
            try:
                orders.append(lane.step(u[k], q[k], ra[k], st[k]))
            except LaneFault as err:
                raise ReplayMismatch(f"{name.upper()} lane replayed on its samples faults at frame {k}: {err}") from None
            o = lane.observe()
            modes.append(float(o.get("mode", np.nan)))
            integrators.append(float(o.get("integrator_deg", np.nan)))
        for what, got in (("order_deg", orders), ("mode", modes), ("integrator_deg", integrators)):
            rec = arrays[f"{name}_{what}"]
            got_a = np.asarray(got, dtype=float)
            bad = ~((got_a == rec) | (np.isnan(got_a) & np.isnan(rec)))
            if bad.any():
                k = int(np.argmax(bad))
                raise ReplayMismatch(
                    f"{name.upper()} lane ({build.identity.describe()}) replayed on its recorded samples gives, at "
                    f"frame {k}, {what} {got_a[k]!r}; the episode records {float(rec[k])!r}: its columns do not "
                    "belong to this scenario's lanes")
        return orders, snap

    com_orders, com_snap = replay(com_law, com_lane, "com")
    _, mon_snap = replay(mon_law, mon_lane, "mon")
    com_w = np.array(com_orders[w0: w1 + 1])
    d_w = np.abs(com_w - np.asarray(col["mon_order_deg"][w0: w1 + 1]))
    total = float(d_w.sum())
    delay_ms = 1000.0 * float(np.mean(np.asarray(column("delay_s"), dtype=float)[w0: w1 + 1]))

    def share(orders: list[float]) -> float:
        if total <= 0.0:
            return 0.0
        return float(min(1.0, max(0.0, 1.0 - float(np.abs(com_w - np.asarray(orders)).sum()) / total)))

    def run_mon(window: list[list[float]], lane: object | None = None, start: object = None,
                forced: list[int] | None = None) -> list[float]:
        """MON over W on ``window``'s samples: from ``start`` (a snapshot) or re-run from frame 0 on its own."""
        lane = lane or mon_lane
        u, q, ra, st = samples["mon"]
        if start is not None:
            lane.restore(start)
        else:
            lane.reset(trim)
            for k in range(w0):
                lane.step(u[k], q[k], ra[k], st[k])
        out = []
        wu, wq, wra, wst = window
        for i, k in enumerate(range(w0, w1 + 1)):
            if forced is not None:
                lane.force_mode(forced[i])
            out.append(lane.step(wu[k], wq[k], wra[k], wst[k]))
        if forced is not None:
            lane.force_mode(None)
        return out

    def differing(*which: str) -> int:
        return int(np.any([arrays[f"com_{s}"][w0: w1 + 1] != arrays[f"mon_{s}"][w0: w1 + 1] for s in which],
                          axis=0).sum())

    causes: list[Cause] = []
    skipped: dict[str, str] = {}
    window_frames = w1 - w0 + 1
    own = samples["mon"]
    mon_start = mon_snap  # MON's own state before W, where it snapshots (else re-run from frame 0)
    for key, subs, what in (("sample:u", (0,), "set-point u"), ("sample:q", (1,), "pitch rate q"),
                            ("sample:wow", (2, 3), "radio altitude and strut")):
        window = [samples["com"][i] if i in subs else own[i] for i in range(4)]
        s = share(run_mon(window, start=mon_start))
        causes.append(Cause(key, s, f"{what} sampled {delay_ms:.2g} ms apart: {pct(s)}",
                            differing(*(SAMPLES[i] for i in subs))))

    com_modes = arrays["com_mode"][w0: w1 + 1]
    if not mon_law.capabilities.get("force_mode"):
        skipped["modes"] = f"MON's law ({mon_law.identity.describe()}) cannot run a forced mode sequence"
    elif np.isnan(com_modes).any():
        skipped["modes"] = f"COM's law ({com_law.identity.describe()}) does not expose its mode"
    else:
        forced = [int(m) for m in com_modes]
        s = share(run_mon(own, start=mon_start, forced=forced))
        mm = arrays["mon_mode"][w0: w1 + 1]
        diff = com_modes != mm
        if diff.any() and not np.isnan(mm).any():
            pairs, counts = np.unique(np.stack([com_modes[diff], mm[diff]], axis=1), axis=0, return_counts=True)
            c_mode, m_mode = (Mode(int(x)).name for x in pairs[int(np.argmax(counts))])
            label = f"modes differ, COM {c_mode} and MON {m_mode}, {int(diff.sum())} frames: {pct(s)}"
        else:
            label = f"COM's modes forced on MON: {pct(s)}"
        causes.append(Cause("modes", s, label, int(diff.sum())))

    same_law = com_law.identity.same_law(mon_law.identity)
    if not same_law:
        skipped["state:lane"] = skipped["param:*"] = "the lanes run different laws"
    elif com_snap is None:
        skipped["state:lane"] = f"the law ({mon_law.identity.describe()}) cannot snapshot and restore its state"
    if "state:lane" not in skipped:
        s = share(run_mon(own, start=com_snap))
        causes.append(Cause("state:lane", s, f"COM's lane state at the window's start: {pct(s)}", window_frames))
    if same_law:
        for name, cv in com_law.parameters.items():
            mv = mon_law.parameters.get(name)
            if cv == mv:
                continue
            lane = mon_law.create_with({name: cv})
            lane.reset(trim)
            u, q, ra, st = own
            orders = [lane.step(u[k], q[k], ra[k], st[k]) for k in range(w1 + 1)][w0:]
            s = share(orders)
            causes.append(Cause(f"param:{name}", s, f"MON {name} {fmt(mv)} vs COM {fmt(cv)}: {pct(s)}",
                                window_frames))
    return finish(causes, (w0, w1), total, skipped)
