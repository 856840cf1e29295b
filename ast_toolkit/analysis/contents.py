"""What a report holds, computed from its run folders: the numbers of ``data/`` and the figures.

:func:`report_contents` computes, per run and over the runs:

* the **overview**: what was tested, how often each oracle fired, the best d, and the effort to
  the first trip and to the first failure of any oracle (episodes counted in candidate order up
  to and including that episode, simulated seconds summed over the same episodes);
* every **failure** (:class:`~ast_toolkit.analysis.rundata.Failure`) and the **requirements** rows;
* the **learning curves** and the oracle counts, drawn;
* the two **PCA views** of the traces (:mod:`ast_toolkit.analysis.features`), drawn, each with
  its explained-variance shares and its top loadings;
* the **clusters**: the failures grouped by mechanism (the unknown left out), each with a
  representative, a traced failure where the mechanism has one, the largest d among them, and
  the time series of a traced representative around its trip.
"""

from __future__ import annotations

import re
import textwrap
from dataclasses import dataclass
from pathlib import PurePath
from typing import Any

import numpy as np

from ast_toolkit.analysis.features import (
    SPECTRUM_BANDS,
    STATE_FEATURES,
    TOP_STATES,
    action_spectrum,
    band_names,
    pca_2d,
    top_loadings,
    top_states,
)
from ast_toolkit.analysis.figures import (
    WINDOW_AFTER_S,
    WINDOW_BEFORE_S,
    Figure,
    learning_curves_figure,
    mechanism_figure,
    mechanism_group,
    mechanism_series,
    oracle_counts_figure,
    plain,
    scatter,
)
from ast_toolkit.analysis.rundata import UNKNOWN, RunData
from ast_toolkit.contract import ORACLES
from ast_toolkit.lanelaw import LawError, LawIdentity
from ast_toolkit.lanes import lane_laws
from ast_toolkit.measures.attribution import factors_available
from ast_toolkit.requirements import rho_column, time_column
from ast_toolkit.traces import Trace

#: Markers of the runs in the PCA views and learning curves, in run order.
MARKERS = "os^Dv<>p*hX"


@dataclass
class MechanismData:
    """The data file of a mechanism figure: its series around the trip, and what they are."""

    name: str
    """the figure's name (``mechanism_<slug>``), also the data files' stem"""
    series: dict[str, np.ndarray]
    """:data:`~ast_toolkit.analysis.figures.SERIES` -> (T,) array"""
    record: dict[str, Any]
    """the JSON record beside the series: mechanism, causes, trace, episode, oracle, window, units"""


@dataclass
class Report:
    """Everything a report shows, as data (each list of dicts is one of ``data/*.json``)."""

    runs: list[RunData]
    overview: list[dict[str, Any]]
    """one row per run"""
    failures: list[dict[str, Any]]
    """one row per failure, in run then episode order"""
    curves: list[dict[str, Any]]
    """best fitness per generation per run"""
    pca_views: dict[str, Any]
    """``spectra`` and ``states``, each present only with enough traces"""
    clusters: list[dict[str, Any]]
    """one per mechanism, most failures first"""
    requirements: list[dict[str, Any]]
    """one row per run and requirement"""
    figures: dict[str, Figure]
    mechanism_data: list[MechanismData]


def slug(text: str) -> str:
    """A file-name slug of a mechanism's name."""
    return re.sub(r"[^a-z0-9]+", "_", text.lower()).strip("_") or "mechanism"


def _first(run: RunData, oracles: tuple[str, ...]) -> tuple[int | None, float | None]:
    """Episodes and simulated seconds (s) up to and including the first valid episode in which one
    of ``oracles`` fired, in candidate order; (None, None) if none did."""
    sim_s = 0.0
    for n, row in enumerate(sorted(run.rows, key=lambda r: r.episode), start=1):
        sim_s += row.number("duration_s") or 0.0
        if any(row.fired(o) for o in oracles):
            return n, sim_s
    return None, None


def _lanes(r: RunData) -> dict[str, str]:
    """What each lane ran (from run.json; a folder that does not record it flew the built-in law) and
    the factors the attribution evaluates for those laws."""
    recorded = r.info.get("lanes") if isinstance(r.info.get("lanes"), dict) else {}
    out = {}
    for name in ("com", "mon"):
        rec = recorded.get(name)
        try:
            out[f"{name}_law"] = LawIdentity(**{k: str(rec.get(k, "")) for k in LawIdentity.__dataclass_fields__}
                                             ).describe() if isinstance(rec, dict) else "built-in law pitch"
        except TypeError:
            out[f"{name}_law"] = "unrecorded"
    try:
        done, skipped = factors_available(r.scenario)
        laws = lane_laws(r.scenario)
    except LawError as err:
        out["factors"], out["factors_skipped"] = "", f"the lanes' laws cannot be built here: {err}"
        out["com_signals"] = out["mon_signals"] = ""
        return out
    for name in ("com", "mon"):
        out[f"{name}_signals"] = ", ".join(laws[name].signals)
    label = {"param:*": "parameters"}
    out["factors"] = ", ".join(label.get(f, f) for f in done)
    out["factors_skipped"] = "; ".join(f"{label.get(f, f)}: {why}" for f, why in skipped.items())
    return out


def _overview(r: RunData) -> dict[str, Any]:
    # A failure oracle counts in valid episodes only (an invalid episode is never a finding);
    # sim_fault counts the invalid ones.
    counts = {o: sum(1 for row in r.rows if (row.fired(o) if o != "sim_fault" else bool(row.get("sim_fault_s"))))
              for o in ORACLES}
    n_fail, s_fail = _first(r, tuple(o for o in ORACLES if o != "sim_fault"))
    n_trip, s_trip = _first(r, ("monitor_trip",))
    return {
        "run": str(r.path), "run_dir": r.given_dir, "agent": r.info["agent"], "policy": r.info["policy"],
        "seed": r.info["seed"], "budget_episodes": r.info["budget"]["episodes"],
        "budget_sim_seconds": r.info["budget"]["sim_seconds"], "episodes": r.info["episodes"],
        "sim_seconds": r.info["sim_seconds"], "scenario": r.scenario.name,
        "toolkit": r.info["versions"]["ast_toolkit"], "jsbsim": r.info["versions"]["jsbsim"],
        "best_max_d_deg": max((d for x in r.rows if x.valid and (d := x.number("max_d_deg")) is not None),
                              default=0.0),
        "episodes_to_first_trip": n_trip, "sim_s_to_first_trip": s_trip,
        "episodes_to_first_failure": n_fail, "sim_s_to_first_failure": s_fail,
        "failing_episodes": len({f.episode for f in r.failures}),
        "invalid_episodes": sum(1 for x in r.rows if not x.valid),
        "traces": len(r.traces), "trip_facts_in_table": r.has_facts,
        **_lanes(r),
        **{f"n_{o}": c for o, c in counts.items()},
    }


def _failure_rows(runs: list[RunData]) -> list[dict[str, Any]]:
    return [{
        "run": r.label, "episode": f.episode, "seed": f.seed, "generation": f.generation, "oracle": f.oracle,
        "time_s": f.time_s, "max_d_deg": f.max_d_deg, "mechanism": f.mechanism,
        "cause": f.finding.cause if f.finding is not None else None,
        "causes": f.finding.causes if f.finding is not None else f.detail, "named_from": f.source,
        "trace": None if f.trace is None else r.command_path(f.trace),
        "trace_command": None if f.trace is not None else f"ast-toolkit trace {r.given_dir} {f.episode}",
    } for r in runs for f in r.failures]


def requirement_summary(runs: list[RunData]) -> list[dict[str, Any]]:
    """Per run and requirement: the valid episodes that falsified it, the episodes up to the first of
    them (candidate order), and the least robustness over the valid episodes."""
    out = []
    for r in runs:
        ordered = sorted(r.rows, key=lambda x: x.episode)
        for name in r.requirements:
            robustness = [rho for x in ordered if x.valid and (rho := x.number(rho_column(name))) is not None]
            falsified = [n for n, x in enumerate(ordered, start=1)
                         if x.valid and x.number(time_column(name)) is not None]
            out.append({"run": r.label, "requirement": name, "formula": next(
                q.formula for q in r.scenario.requirements if q.name == name),
                "falsified_episodes": len(falsified),
                "episodes_to_first_falsification": falsified[0] if falsified else None,
                "min_robustness": min(robustness, default=None)})
    return out


def _mechanism_of(run: RunData, trace: Trace) -> str:
    f = run.findings.get(str(trace.path))
    if f is None:
        return "no failure"
    return mechanism_group(f.mechanism)


def _pca_views(runs: list[RunData], markers: dict[str, str], figures: dict[str, Figure]) -> dict[str, Any]:
    """The two PCA views over the traces; their figures go into ``figures``."""
    traced = [(r, t) for r in runs for t in r.traces]
    frame_s = runs[0].scenario.fcc.frame_s
    spectra = np.array([action_spectrum(t["action_u"], r.scenario.fcc.frame_s) for r, t in traced]) \
        if traced else np.zeros((0, SPECTRUM_BANDS))
    views: dict[str, Any] = {}
    res = pca_2d(spectra)
    if res is not None:
        scores, var, comps = res
        loads = top_loadings(comps, band_names(frame_s))
        pts = [(scores[i], _mechanism_of(r, t), r.label) for i, (r, t) in enumerate(traced)]
        figures["pca_spectra"] = scatter(pts, "PCA over the action spectra (one point per trace)", var, loads, markers)
        views["spectra"] = {"explained_variance": var.tolist(), "features": band_names(frame_s),
                            "loadings": comps.tolist(), "top_loadings": loads, "points": [
            {"trace": str(t.path), "run": r.label, "mechanism": _mechanism_of(r, t), "pc1": float(scores[i, 0]),
             "pc2": float(scores[i, 1])} for i, (r, t) in enumerate(traced)]}
    states = [(r, t, top_states(t)) for r, t in traced]
    if states:
        res = pca_2d(np.concatenate([s for _, _, s in states]))
        if res is not None:
            scores, var, comps = res
            loads = top_loadings(comps, list(STATE_FEATURES))
            owners = [(r, t) for r, t, s in states for _ in range(len(s))]
            pts = [(scores[i], _mechanism_of(r, t), r.label) for i, (r, t) in enumerate(owners)]
            figures["pca_states"] = scatter(
                pts, f"PCA over the {TOP_STATES} most rewarding states of each trace", var, loads, markers)
            views["states"] = {"explained_variance": var.tolist(), "features": list(STATE_FEATURES),
                               "loadings": comps.tolist(), "top_loadings": loads, "points": [
                {"trace": str(t.path), "run": r.label, "mechanism": _mechanism_of(r, t), "pc1": float(scores[i, 0]),
                 "pc2": float(scores[i, 1])} for i, (r, t) in enumerate(owners)]}
    return views


def _clusters(runs: list[RunData], figures: dict[str, Figure]) -> tuple[list[dict[str, Any]], list[MechanismData]]:
    """Every named failure grouped by mechanism, and the figures (into ``figures``) and data of the
    traced representatives."""
    traces_by_path = {(id(r), t.path.relative_to(r.path).as_posix()): t for r in runs for t in r.traces}
    groups: dict[str, dict[str, Any]] = {}
    for r in runs:
        for f in r.failures:
            if f.mechanism == UNKNOWN:
                continue
            c = groups.setdefault(f.mechanism, {"count": 0, "traced": 0, "runs": set(), "best": None})
            c["count"] += 1
            c["traced"] += f.trace is not None
            c["runs"].add(r.label)
            key = (f.trace is not None, f.max_d_deg)
            if c["best"] is None or key > c["best"][0]:
                c["best"] = (key, r, f)
    clusters, data = [], []
    for mech in sorted(groups, key=lambda m: (-groups[m]["count"], m)):
        c = groups[mech]
        _, r, f = c["best"]
        entry: dict[str, Any] = {
            "mechanism": mech, "count": c["count"], "traced": c["traced"], "runs": sorted(c["runs"]),
            "episode": f.episode, "run_label": r.label, "max_d_deg": f.max_d_deg, "oracle": f.oracle,
            "time_s": f.time_s, "evidence": f.finding.evidence if f.finding is not None else {},
            "cause": f.finding.cause if f.finding is not None else None,
            "causes": f.finding.causes if f.finding is not None else f.detail,
            "representative": None, "trace_command": None, "figure": None}
        if f.trace is None:
            path = r.command_path(f"traces/episode-{f.episode:07d}.mcap")
            entry["trace_command"] = f"ast-toolkit trace {r.given_dir} {f.episode}"
        else:
            path = r.command_path(f.trace)
            entry["representative"] = path
            trace = traces_by_path.get((id(r), PurePath(f.trace).as_posix()))
            if trace is not None:
                name = f"mechanism_{slug(mech)}"
                series = mechanism_series(trace, f.time_s, r.scenario.monitor.threshold_deg)
                title = plain(f"{mech}: {r.label}, episode {f.episode}"
                              + (f"\n{textwrap.fill(entry['causes'], 95)}" if entry["causes"] else ""))
                t0_label = f"{f.oracle.replace('_', ' ')} at {f.time_s:.2f} s"
                figures[name] = mechanism_figure(series, f.time_s, title, t0_label)
                data.append(MechanismData(name, series, {
                    "mechanism": mech, "causes": entry["causes"], "trace": path, "episode": f.episode,
                    "oracle": f.oracle, "time_s": f.time_s,
                    "window_s": [f.time_s - WINDOW_BEFORE_S, f.time_s + WINDOW_AFTER_S]}))
                entry["figure"] = name
        entry["replay"] = f"ast-toolkit replay {path}"
        entry["view"] = f"ast-toolkit view {path}"
        clusters.append(entry)
    return clusters, data


def report_contents(runs: list[RunData]) -> Report:
    """The contents of the report of ``runs`` (at least one), figures drawn."""
    markers = dict(zip([r.label for r in runs], MARKERS, strict=False))
    figures: dict[str, Figure] = {}
    overview = [_overview(r) for r in runs]
    curves = [(r.label, [int(g["episodes"]) for g in r.generations], [float(g["best_fitness"]) for g in r.generations])
              for r in runs]
    sc = runs[0].scenario
    figures["learning_curves"] = learning_curves_figure(
        curves, markers, sc.monitor.threshold_deg if all(r.scenario.campaign.objective == "sustained_d" for r in runs)
        else None, sc.campaign.objective)
    figures["oracle_counts"] = oracle_counts_figure([(r.label, [o[f"n_{k}"] for k in ORACLES])
                                                     for r, o in zip(runs, overview, strict=True)])
    pca_views = _pca_views(runs, markers, figures)
    clusters, mechanism_data = _clusters(runs, figures)
    return Report(runs=runs, overview=overview, failures=_failure_rows(runs),
                  curves=[{"run": label, "episodes": a, "best_fitness": b}
                          for label, x, y in curves for a, b in zip(x, y, strict=True)],
                  pca_views=pca_views, clusters=clusters, requirements=requirement_summary(runs), figures=figures,
                  mechanism_data=mechanism_data)
