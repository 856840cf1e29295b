"""``ast-toolkit report``: a self-contained HTML page, a Markdown summary and the data behind them.

What a reviewer files: what was tested (scenario, attacker, budget, seeds, versions), how often each
oracle fired, the best d, the effort to the first trip and to the first failure of any oracle, the
learning curves, every failing episode with its mechanism and how to reproduce it, a time-series
figure of each mechanism's representative around its trip, and two PCA views of the saved
episodes (the traces: every failure traced and the best of each generation):

* over the **frequency spectra of the actions** (|FFT| of u in ``SPECTRUM_BANDS`` log-spaced
  bands from 0.1 Hz to the Nyquist frequency, log-scaled), and
* over the **n = 20 most rewarding states** of each episode (the frames of largest d; the
  features of ``STATE_FEATURES``, standardised),

each with its explained-variance shares and its top loadings (what drives each component), the
failures marked by mechanism (:mod:`ast_toolkit.measures.mechanism`).

Every failing episode is named by its trip's root cause, the counterfactual attribution of
:mod:`ast_toolkit.measures.attribution`, which the episodes table records for every tripped episode
(``mechanism``, ``cause``, ``causes``), traced or not; the failures table gives each one's causes with
their shares of d, and each mechanism's figure its representative's. A run folder written before
those columns gets its trips named from their traces where traced and by the rules on the facts of
its ``trip_*`` columns otherwise; one written before those too, from its traces only (and says so). The ``replay``, ``view`` and ``trace`` commands name
the run folder as it was given to ``ast-toolkit run`` (``run.json``'s ``run_dir``), so they work
from the folder the campaign was started in.

Figures are drawn at ``FIGURE_DPI`` and shown at their pixel size (:data:`FIGURE_CSS_SCALE`), so
their smallest text is ``MIN_FONT_PT / 72 * FIGURE_DPI * FIGURE_CSS_SCALE`` px high on a 1000 px
page (``data/figures.json`` records each figure's size, dpi, smallest font and CSS width).
"""

from __future__ import annotations

import base64
import csv
import html
import io
import json
import re
import textwrap
import tomllib
from dataclasses import dataclass, field
from pathlib import Path, PurePath
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.text import Text  # noqa: E402
from sklearn.decomposition import PCA  # noqa: E402

from ast_toolkit.contract import ORACLES  # noqa: E402
from ast_toolkit.fileio import atomic_write_bytes, atomic_write_text  # noqa: E402
from ast_toolkit.measures.attribution import DISSIMILAR  # noqa: E402
from ast_toolkit.measures.facts import FACT_COLUMNS  # noqa: E402
from ast_toolkit.measures.mechanism import (  # noqa: E402
    ATTRIBUTION_COLUMNS,
    MECHANISMS,
    Finding,
    MissingFacts,
    classify,
    classify_row,
    first_failure,
    row_failed,
    row_times,
)
from ast_toolkit.requirements import by_column, rho_column, time_column  # noqa: E402
from ast_toolkit.runfolder import (  # noqa: E402
    EPISODES_FILE,
    GENERATIONS_FILE,
    ORACLE_COLUMNS,
    RUN_FILES,
    SCENARIO_FILE,
    RunFolderError,
    check_no_links,
    read_episodes,
    read_generations,
    read_run_json,
)
from ast_toolkit.scenario import Scenario, ScenarioError, scenario_from_dict  # noqa: E402
from ast_toolkit.traces import Trace, TraceError, read_trace  # noqa: E402

SPECTRUM_BANDS = 24
TOP_STATES = 20
TOP_LOADINGS = 3
STATE_FEATURES = ("h_agl_ft", "hdot_fps", "vc_kts", "theta_deg", "q_dps", "alpha_deg", "nz_g", "main_wow",
                  "com_mode", "mon_mode", "integrator_gap_deg", "u_cmd_dps", "delay_s")
COLORS = {"high-frequency input": "#d62728", "integrator drift": "#1f77b4",
          "landing bounce / mode mismatch": "#2ca02c", DISSIMILAR: "#ff7f0e", "other": "#9467bd",
          "no failure": "#bbbbbb"}
UNKNOWN = "unknown (no trace, no trip facts)"
#: Seconds of a representative's trace drawn before and after its trip (or first failure).
WINDOW_BEFORE_S = 3.0
WINDOW_AFTER_S = 0.5
FIGURE_DPI = 100
#: CSS pixels per figure pixel: figures are shown at their own size on the page.
FIGURE_CSS_SCALE = 1.0
MIN_FONT_PT = 9.0
PAGE_WIDTH_PX = 1000
_RC = {"font.size": 10.0, "axes.titlesize": 11.0, "axes.labelsize": 10.0, "xtick.labelsize": MIN_FONT_PT,
       "ytick.labelsize": MIN_FONT_PT, "legend.fontsize": MIN_FONT_PT, "figure.dpi": FIGURE_DPI}


class ReportError(ValueError):
    """A run folder that cannot be reported on (missing or corrupt file); names the file."""


@dataclass
class Failure:
    """One failing episode of a run: what fired, when, its mechanism, and how to see it again."""

    episode: int
    seed: int
    generation: int
    oracle: str
    time_s: float
    max_d_deg: float
    mechanism: str
    source: str  # "table" (the attribution or trip facts of episodes.csv), "trace", or "" (unknown)
    trace: str | None  # the trace's path relative to the run folder, None if not traced
    finding: Finding | None
    detail: str = ""  # a falsified requirement's deciding sub-formula and robustness


@dataclass
class RunData:
    path: Path
    info: dict[str, Any]
    scenario: Scenario
    rows: list[dict[str, str]]
    generations: list[dict[str, str]]
    traces: list[Trace] = field(default_factory=list)
    findings: dict[str, Finding] = field(default_factory=dict)  # trace path -> finding (failures only)
    failures: list[Failure] = field(default_factory=list)
    has_facts: bool = True
    has_attribution: bool = True
    requirements: tuple[str, ...] = ()  # the names of the scenario's requirements, in order

    @property
    def label(self) -> str:
        return f"{self.info['agent']} seed {self.info['seed']}"

    @property
    def given_dir(self) -> str:
        """The run folder as given to ``ast-toolkit run`` (or, for older folders, to ``report``)."""
        return str(self.info.get("run_dir") or self.path)

    def command_path(self, rel: str) -> str:
        """A path inside the run folder as the commands printed in the report name it."""
        return str(PurePath(self.given_dir) / rel)


def _num(row: dict[str, str], key: str, where: Path, default: float | None = None) -> float | None:
    text = row.get(key, "")
    if text in ("", None):
        return default
    try:
        return float(text)
    except ValueError:
        raise ReportError(f"{where}: episode {row.get('episode')!r}: {key} is {text!r}, expected a number") from None


def load_run(path: str | Path) -> RunData:
    """Read a run folder and its traces; a missing or corrupt file raises :class:`ReportError`."""
    path = Path(path)
    if not path.is_dir():
        raise ReportError(f"{path}: not a run folder (no such directory)")
    for name in RUN_FILES:
        if not (path / name).is_file():
            raise ReportError(f"{path / name}: missing (a run folder holds {', '.join(RUN_FILES)})")
    try:
        check_no_links(path)
        info = read_run_json(path)
    except RunFolderError as err:
        raise ReportError(str(err)) from None
    try:
        scenario = scenario_from_dict(tomllib.loads((path / SCENARIO_FILE).read_text()), str(path / SCENARIO_FILE))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise ReportError(f"{path / SCENARIO_FILE}: corrupt ({err})") from None
    except ScenarioError as err:
        raise ReportError(str(err)) from None
    try:
        rows, names = read_episodes(path)
    except RunFolderError as err:
        raise ReportError(str(err)) from None
    for row in rows:  # every number the report prints or sums, checked once
        for key in ("episode", "generation", "seed"):
            if not re.fullmatch(r"-?\d+", row[key] or ""):
                raise ReportError(f"{path / EPISODES_FILE}: {key} is {row[key]!r}, expected an integer")
        for key in ("max_d_deg", "duration_s", *ORACLE_COLUMNS, *FACT_COLUMNS,
                    *(c for r in scenario.requirements for c in (rho_column(r.name), time_column(r.name)))):
            _num(row, key, path / EPISODES_FILE)
        if row["trace"] and (PurePath(row["trace"]).is_absolute() or ".." in PurePath(row["trace"]).parts):
            raise ReportError(f"{path / EPISODES_FILE}: trace {row['trace']!r} is not a path inside the run folder")
    # A table that disagrees with run.json (cut short, or from another run) is a corrupt file.
    if len(rows) != info["episodes"]:
        raise ReportError(f"{path / EPISODES_FILE}: {len(rows)} episodes, run.json counts {info['episodes']}: the "
                          "table is cut short or not this run's (a campaign still running writes both once a "
                          "generation: try again)")
    try:
        gens = read_generations(path)
    except RunFolderError as err:
        raise ReportError(str(err)) from None
    if gens and info.get("generations") is not None and len(gens) != info["generations"]:
        raise ReportError(f"{path / GENERATIONS_FILE}: {len(gens)} generations, run.json counts "
                          f"{info['generations']}: the table is cut short or not this run's")
    run = RunData(path, info, scenario, rows, gens, has_facts=all(c in names for c in FACT_COLUMNS),
                  has_attribution=all(c in names for c in ATTRIBUTION_COLUMNS),
                  requirements=tuple(r.name for r in scenario.requirements if rho_column(r.name) in names))
    by_rel: dict[str, Finding] = {}
    for rel in sorted({r["trace"] for r in rows if r["trace"]}):
        try:
            trace = read_trace(path / rel)
        except TraceError as err:
            raise ReportError(str(err)) from None
        run.traces.append(trace)
        if any(v is not None for k, v in trace.summary["oracles"].items() if k != "sim_fault"):
            finding = classify(trace.__getitem__, trace.events, scenario)
            run.findings[str(trace.path)] = by_rel[rel] = finding
    for row in rows:
        if not row_failed(row):
            continue
        rel = row["trace"] or None
        try:
            finding, source = classify_row(row, scenario), "table"
        except MissingFacts:
            finding = by_rel.get(rel) if rel else None
            source = "trace" if finding is not None else ""
        if (finding is not None and source == "table" and finding.oracle == "monitor_trip" and finding.cause is None
                and not row.get("causes") and rel in by_rel):
            finding, source = by_rel[rel], "trace"  # a trip the rules named in an older table: its attribution
        times = row_times(row)
        oracle = finding.oracle if finding is not None else (
            "monitor_trip" if times["monitor_trip"] is not None else first_failure(times))
        run.failures.append(Failure(
            episode=int(row["episode"]), seed=int(row["seed"]), generation=int(row["generation"]), oracle=oracle,
            time_s=float(times[oracle]), max_d_deg=_num(row, "max_d_deg", path, 0.0),
            mechanism=finding.mechanism if finding is not None else UNKNOWN, source=source, trace=rel,
            finding=finding))
    # Each falsified requirement of a valid episode is a failure too, named by the requirement.
    for row in rows:
        if not row.valid:
            continue
        for name in run.requirements:
            t_s = _num(row, time_column(name), path / EPISODES_FILE)
            if t_s is None:
                continue
            rho = _num(row, rho_column(name), path / EPISODES_FILE)
            run.failures.append(Failure(
                episode=int(row["episode"]), seed=int(row["seed"]), generation=int(row["generation"]),
                oracle=f"requirement:{name}", time_s=t_s, max_d_deg=_num(row, "max_d_deg", path, 0.0),
                mechanism=f"requirement: {name}", source="table", trace=row["trace"] or None, finding=None,
                detail=f"decided by {row.get(by_column(name)) or '?'}, robustness {rho:.4g}"))
    run.failures.sort(key=lambda f: (f.episode, f.oracle.startswith("requirement:")))
    return run


# -- features -----------------------------------------------------------------------------------


def band_edges_hz(frame_s: float) -> np.ndarray:
    """The (SPECTRUM_BANDS + 1,) edges of the spectrum bands, Hz: 0.1 Hz to the Nyquist frequency."""
    return np.geomspace(0.1, 0.5 / frame_s, SPECTRUM_BANDS + 1)


def band_names(frame_s: float) -> list[str]:
    edges = band_edges_hz(frame_s)
    return [f"u {lo:.2g}-{hi:.2g} Hz" for lo, hi in zip(edges[:-1], edges[1:], strict=True)]


def action_spectrum(u: np.ndarray, frame_s: float) -> np.ndarray:
    """log(1 + |FFT|) of u (mean removed) summed in SPECTRUM_BANDS log-spaced bands, (bands,)."""
    if len(u) < 4:
        return np.zeros(SPECTRUM_BANDS)
    mag = np.abs(np.fft.rfft(u - u.mean())) / len(u)
    freq = np.fft.rfftfreq(len(u), frame_s)
    edges = band_edges_hz(frame_s)
    idx = np.clip(np.searchsorted(edges, freq, side="right") - 1, 0, SPECTRUM_BANDS - 1)
    bands = np.zeros(SPECTRUM_BANDS)
    np.add.at(bands, idx[freq >= edges[0]], mag[freq >= edges[0]])
    return np.log1p(100.0 * bands)


def top_states(trace: Trace, n: int = TOP_STATES) -> np.ndarray:
    """The STATE_FEATURES at the n frames of largest d, (n, features)."""
    d = trace["d_deg"]
    k = np.argsort(-d, kind="stable")[:n]
    cols = []
    for name in STATE_FEATURES:
        if name == "integrator_gap_deg":
            cols.append(np.abs(trace["com_integrator_deg"] - trace["mon_integrator_deg"])[k])
        else:
            cols.append(trace[name][k])
    return np.stack(cols, axis=1)


def _pca(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """2-D PCA scores, explained-variance shares and (2, features) loadings, or None with too few
    distinct points."""
    if len(x) < 3:
        return None
    std = x.std(axis=0)
    z = (x - x.mean(axis=0)) / np.where(std > 0, std, 1.0)
    if np.allclose(z, 0.0):
        return None
    pca = PCA(n_components=2, svd_solver="full").fit(z)
    return pca.transform(z), pca.explained_variance_ratio_, pca.components_


def top_loadings(components: np.ndarray, names: list[str], n: int = TOP_LOADINGS) -> list[list[dict[str, Any]]]:
    """For each component, its ``n`` largest loadings by magnitude: ``{"feature", "loading"}``."""
    out = []
    for comp in components:
        order = np.argsort(-np.abs(comp), kind="stable")[:n]
        out.append([{"feature": names[i], "loading": float(comp[i])} for i in order])
    return out


def loading_text(loadings: list[dict[str, Any]]) -> str:
    return ", ".join(f"{'+' if x['loading'] >= 0 else '-'}{abs(x['loading']):.2f} {x['feature']}" for x in loadings)


# -- figures ------------------------------------------------------------------------------------


@dataclass
class Figure:
    """A drawn figure: its PNG and what the page needs to show its text at a readable size."""

    png: bytes
    width_in: float
    height_in: float
    dpi: float
    min_font_pt: float

    @property
    def width_px(self) -> int:
        return int(round(self.width_in * self.dpi))

    @property
    def css_width_px(self) -> int:
        return int(round(self.width_px * FIGURE_CSS_SCALE))

    @property
    def min_text_px(self) -> float:
        """Height of the smallest text on the page, CSS px: points -> figure pixels -> CSS pixels."""
        return self.min_font_pt / 72.0 * self.dpi * self.css_width_px / self.width_px

    def record(self) -> dict[str, float]:
        return {"width_in": self.width_in, "height_in": self.height_in, "dpi": self.dpi,
                "png_width_px": self.width_px, "css_width_px": self.css_width_px,
                "min_font_pt": self.min_font_pt, "min_text_px": self.min_text_px}


def _new_figure(width_in: float, height_in: float, rows: int = 1, **kw):
    with plt.rc_context(_RC):
        return plt.subplots(rows, 1, figsize=(width_in, height_in), dpi=FIGURE_DPI, layout="constrained", **kw)


def _png(fig) -> Figure:
    """Render ``fig`` at its own size (no tight crop: the PNG is width_in x dpi pixels wide)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=FIGURE_DPI)
    # After drawing, so that every tick label the axes made is counted.
    texts = [t for t in fig.findobj(Text) if t.get_visible() and t.get_text().strip()]
    min_pt = min((t.get_fontsize() for t in texts), default=MIN_FONT_PT)
    w, h = fig.get_size_inches()
    plt.close(fig)
    return Figure(buf.getvalue(), float(w), float(h), float(FIGURE_DPI), float(min_pt))


def _plain(text: str) -> str:
    """Text read from a file, for a figure: no mathtext (a ``$`` is a dollar sign)."""
    return text.replace("$", r"\$")


def _mechanism_of(run: RunData, trace: Trace) -> str:
    f = run.findings.get(str(trace.path))
    if f is None:
        return "no failure"
    return mechanism_group(f.mechanism)


def mechanism_group(mechanism: str) -> str:
    """The colour group of a mechanism: its name, ``dissimilar lanes`` for every parameter cause, or
    ``other``."""
    if mechanism.startswith(f"{DISSIMILAR}:"):
        return DISSIMILAR
    return mechanism if mechanism in COLORS else "other"


def _scatter(points: list[tuple[np.ndarray, str, str]], title: str, var: np.ndarray,
             loadings: list[list[dict[str, Any]]], markers: dict[str, str]) -> Figure:
    with plt.rc_context(_RC):
        fig, ax = _new_figure(8.0, 5.6)
        for mech in [*MECHANISMS[:-1], DISSIMILAR, MECHANISMS[-1], "no failure"]:
            for label, marker in markers.items():
                xy = np.array([p for p, m, lab in points if m == mech and lab == label])
                if len(xy):
                    ax.scatter(xy[:, 0], xy[:, 1], s=22, marker=marker, color=COLORS[mech], alpha=0.8,
                               label=_plain(f"{mech}" + (f" ({label})" if len(markers) > 1 else "")))
        ax.set_xlabel(f"PC1 ({var[0]:.0%} of variance): {loading_text(loadings[0][:2])}")
        ax.set_ylabel(f"PC2 ({var[1]:.0%}): {loading_text(loadings[1][:2])}")
        ax.set_title(title)
        ax.grid(alpha=0.3)
        ax.legend(loc="best")
        return _png(fig)


MODE_NAMES = ("FLIGHT", "FLARE", "GROUND")
#: The series of a mechanism figure: (data-file column, trace column or None when derived).
SERIES = ("t_s", "d_deg", "threshold_deg", "com_order_deg", "mon_order_deg", "u_cmd_dps", "com_u_dps",
          "mon_u_dps", "delay_ms", "com_mode", "mon_mode", "com_integrator_deg", "mon_integrator_deg")


def mechanism_series(trace: Trace, t0_s: float, threshold_deg: float) -> dict[str, np.ndarray]:
    """The plotted series of a trace between ``t0_s - WINDOW_BEFORE_S`` and ``t0_s + WINDOW_AFTER_S``."""
    t = trace["t_s"]
    sel = (t >= t0_s - WINDOW_BEFORE_S) & (t <= t0_s + WINDOW_AFTER_S)
    out = {}
    for name in SERIES:
        if name == "threshold_deg":
            out[name] = np.full(int(sel.sum()), threshold_deg)
        elif name == "delay_ms":
            out[name] = trace["delay_s"][sel] * 1000.0
        else:
            out[name] = trace[name][sel]
    return out


def mechanism_figure(series: dict[str, np.ndarray], t0_s: float, title: str, t0_label: str) -> Figure:
    """Six panels around the trip: d and the threshold, both orders, u, the MON delay, both modes,
    both integrators; time in s on the shared x axis."""
    t = series["t_s"]
    with plt.rc_context(_RC):
        fig, axes = _new_figure(9.0, 11.0, rows=6, sharex=True)
        ax = axes[0]
        ax.plot(t, series["d_deg"], color="k", lw=1.2, label="d")
        ax.plot(t, series["threshold_deg"], color="r", ls="--", lw=1, label="threshold")
        ax.set_ylabel("d, deg")
        ax.set_title(title)
        ax = axes[1]
        ax.plot(t, series["com_order_deg"], lw=1.1, label="COM order")
        ax.plot(t, series["mon_order_deg"], lw=1.1, ls="--", label="MON order")
        ax.set_ylabel("order, deg")
        ax = axes[2]
        ax.plot(t, series["u_cmd_dps"], color="0.3", lw=1.1, label="u command")
        ax.plot(t, series["com_u_dps"], lw=0.9, label="u as COM sampled")
        ax.plot(t, series["mon_u_dps"], lw=0.9, ls="--", label="u as MON sampled")
        ax.set_ylabel("u, deg/s")
        ax = axes[3]
        ax.plot(t, series["delay_ms"], color="tab:purple", lw=1.1, label="MON delay")
        ax.set_ylabel("MON delay, ms")
        ax = axes[4]
        ax.step(t, series["com_mode"], where="post", lw=1.3, label="COM mode")
        ax.step(t, series["mon_mode"], where="post", lw=1.3, ls="--", label="MON mode")
        ax.set_yticks(range(len(MODE_NAMES)), MODE_NAMES)
        ax.set_ylim(-0.3, 2.3)
        ax.set_ylabel("mode")
        ax = axes[5]
        ax.plot(t, series["com_integrator_deg"], lw=1.1, label="COM integrator")
        ax.plot(t, series["mon_integrator_deg"], lw=1.1, ls="--", label="MON integrator")
        ax.set_ylabel("integrator, deg")
        ax.set_xlabel("simulated time, s")
        for ax in axes:
            ax.axvline(t0_s, color="r", lw=0.8, alpha=0.6)
            ax.grid(alpha=0.3)
            ax.legend(loc="upper left", ncols=3)
        axes[0].annotate(t0_label, (t0_s, 1.0), xycoords=("data", "axes fraction"), ha="right", va="top",
                         color="r", fontsize=MIN_FONT_PT)
        return _png(fig)


def slug(text: str) -> str:
    """A file-name slug of a mechanism's name."""
    return re.sub(r"[^a-z0-9]+", "_", text.lower()).strip("_") or "mechanism"


# -- the report ---------------------------------------------------------------------------------


def _first(run: RunData, oracles: tuple[str, ...]) -> tuple[int | None, float | None]:
    """Episodes and simulated seconds (s) up to and including the first valid episode in which one
    of ``oracles`` fired, in candidate order; (None, None) if none did."""
    sim_s = 0.0
    for n, row in enumerate(sorted(run.rows, key=lambda r: int(r["episode"])), start=1):
        sim_s += float(row["duration_s"] or 0.0)
        if any(row.fired(o) for o in oracles):
            return n, sim_s
    return None, None


def _budget_text(budget: dict[str, Any]) -> str:
    parts = []
    if budget["episodes"]:
        parts.append(f"{budget['episodes']} episodes")
    if budget["sim_seconds"]:
        parts.append(f"{budget['sim_seconds']:,.0f} simulated s")
    return " / ".join(parts) or "none"


def build_report(run_dirs: list[str | Path], out: str | Path) -> Path:
    """Write ``index.html``, ``summary.md`` and ``data/`` for the runs into ``out``; return the page."""
    runs = [load_run(p) for p in run_dirs]
    if not runs:
        raise ReportError("no run folder given")
    out = Path(out)
    data_dir = out / "data"
    markers = dict(zip([r.label for r in runs], "os^Dv<>p*hX", strict=False))
    figures: dict[str, Figure] = {}
    data: dict[str, Any] = {}

    # What was tested, and what was found.
    failure_oracles = tuple(o for o in ORACLES if o != "sim_fault")
    overview = []
    for r in runs:
        # A failure oracle counts in valid episodes only (an invalid episode is never a finding);
        # sim_fault counts the invalid ones.
        counts = {o: sum(1 for row in r.rows if row.get(f"{o}_s") and (o == "sim_fault" or row.valid))
                  for o in ORACLES}
        n_fail, s_fail = _first(r, failure_oracles)
        n_trip, s_trip = _first(r, ("monitor_trip",))
        overview.append({
            "run": str(r.path), "run_dir": r.given_dir, "agent": r.info["agent"], "policy": r.info["policy"],
            "seed": r.info["seed"], "budget_episodes": r.info["budget"]["episodes"],
            "budget_sim_seconds": r.info["budget"]["sim_seconds"], "episodes": r.info["episodes"],
            "sim_seconds": r.info["sim_seconds"], "scenario": r.scenario.name,
            "toolkit": r.info["versions"]["ast_toolkit"], "jsbsim": r.info["versions"]["jsbsim"],
            "best_max_d_deg": max((float(x["max_d_deg"]) for x in r.rows if x["max_d_deg"] and x.valid),
                                  default=0.0),
            "episodes_to_first_trip": n_trip, "sim_s_to_first_trip": s_trip,
            "episodes_to_first_failure": n_fail, "sim_s_to_first_failure": s_fail,
            "failing_episodes": len({f.episode for f in r.failures}), "invalid_episodes": sum(1 for x in r.rows if not x.valid),
            "traces": len(r.traces), "trip_facts_in_table": r.has_facts,
            **{f"n_{o}": c for o, c in counts.items()},
        })
    data["overview"] = overview

    # Every failing episode.
    failures = [{
        "run": r.label, "episode": f.episode, "seed": f.seed, "generation": f.generation, "oracle": f.oracle,
        "time_s": f.time_s, "max_d_deg": f.max_d_deg, "mechanism": f.mechanism,
        "cause": f.finding.cause if f.finding is not None else None,
        "causes": f.finding.causes if f.finding is not None else f.detail, "named_from": f.source,
        "trace": None if f.trace is None else r.command_path(f.trace),
        "trace_command": None if f.trace is not None else f"ast-toolkit trace {r.given_dir} {f.episode}",
    } for r in runs for f in r.failures]
    data["failures"] = failures

    # Learning curves.
    with plt.rc_context(_RC):
        fig, ax = _new_figure(8.0, 4.2)
        curves = []
        for r in runs:
            x = [int(g["episodes"]) for g in r.generations]
            y = [float(g["best_fitness"]) for g in r.generations]
            curves += [{"run": r.label, "episodes": a, "best_fitness": b} for a, b in zip(x, y, strict=True)]
            ax.plot(x, y, marker=markers[r.label], ms=3, label=_plain(r.label))
        thr = runs[0].scenario.monitor.threshold_deg
        objective = runs[0].scenario.campaign.objective
        if all(r.scenario.campaign.objective == "sustained_d" for r in runs):
            ax.axhline(thr, color="k", ls="--", lw=1, label=f"trip threshold {thr:g} deg")
        ax.set_xlabel("episodes")
        ax.set_ylabel(f"best fitness ({objective}" + (", deg)" if objective in ("sustained_d", "max_d") else
                                                      ", deg x frames)" if objective == "return" else ")"))
        ax.grid(alpha=0.3)
        ax.legend()
        figures["learning_curves"] = _png(fig)
    data["learning_curves"] = curves

    # Oracle counts.
    with plt.rc_context(_RC):
        fig, ax = _new_figure(8.0, 3.8)
        width = 0.8 / len(runs)
        for i, row in enumerate(overview):
            ax.bar(np.arange(len(ORACLES)) + i * width, [row[f"n_{o}"] for o in ORACLES], width,
                   label=_plain(runs[i].label))
        ax.set_xticks(np.arange(len(ORACLES)) + 0.4 - width / 2, [o.replace("_", " ") for o in ORACLES])
        ax.set_ylabel("episodes")
        ax.legend()
        figures["oracle_counts"] = _png(fig)

    # The two PCA views over the traces.
    traced = [(r, t) for r in runs for t in r.traces]
    frame_s = runs[0].scenario.fcc.frame_s
    spectra = np.array([action_spectrum(t["action_u"], r.scenario.fcc.frame_s) for r, t in traced]) \
        if traced else np.zeros((0, SPECTRUM_BANDS))
    pca_views: dict[str, Any] = {}
    res = _pca(spectra)
    if res is not None:
        scores, var, comps = res
        loads = top_loadings(comps, band_names(frame_s))
        pts = [(scores[i], _mechanism_of(r, t), r.label) for i, (r, t) in enumerate(traced)]
        figures["pca_spectra"] = _scatter(pts, "PCA over the action spectra (one point per trace)", var, loads,
                                          markers)
        pca_views["spectra"] = {"explained_variance": var.tolist(), "features": band_names(frame_s),
                                "loadings": comps.tolist(), "top_loadings": loads, "points": [
            {"trace": str(t.path), "run": r.label, "mechanism": _mechanism_of(r, t), "pc1": float(scores[i, 0]),
             "pc2": float(scores[i, 1])} for i, (r, t) in enumerate(traced)]}
    states = [(r, t, top_states(t)) for r, t in traced]
    if states:
        x = np.concatenate([s for _, _, s in states])
        res = _pca(x)
        if res is not None:
            scores, var, comps = res
            loads = top_loadings(comps, list(STATE_FEATURES))
            owners = [(r, t) for r, t, s in states for _ in range(len(s))]
            pts = [(scores[i], _mechanism_of(r, t), r.label) for i, (r, t) in enumerate(owners)]
            figures["pca_states"] = _scatter(
                pts, f"PCA over the {TOP_STATES} most rewarding states of each trace", var, loads, markers)
            pca_views["states"] = {"explained_variance": var.tolist(), "features": list(STATE_FEATURES),
                                   "loadings": comps.tolist(), "top_loadings": loads, "points": [
                {"trace": str(t.path), "run": r.label, "mechanism": _mechanism_of(r, t), "pc1": float(scores[i, 0]),
                 "pc2": float(scores[i, 1])} for i, (r, t) in enumerate(owners)]}
    data["pca"] = pca_views

    # Clusters: every failure grouped by mechanism, each with a representative to open (a traced
    # failure if the mechanism has one, the one of largest d), and its time series around the trip.
    traces_by_path = {(id(r), t.path.relative_to(r.path).as_posix()): t for r in runs for t in r.traces}
    clusters: dict[str, dict[str, Any]] = {}
    for r in runs:
        for f in r.failures:
            if f.mechanism == UNKNOWN:
                continue
            c = clusters.setdefault(f.mechanism, {"mechanism": f.mechanism, "count": 0, "traced": 0, "runs": set(),
                                                  "best": None})
            c["count"] += 1
            c["traced"] += f.trace is not None
            c["runs"].add(r.label)
            key = (f.trace is not None, f.max_d_deg)
            if c["best"] is None or key > c["best"][0]:
                c["best"] = (key, r, f)
    cluster_list = []
    for mech in sorted(clusters, key=lambda m: (-clusters[m]["count"], m)):
        c = clusters[mech]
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
                title = _plain(f"{mech}: {r.label}, episode {f.episode}"
                               + (f"\n{textwrap.fill(entry['causes'], 95)}" if entry["causes"] else ""))
                t0_label = f"{f.oracle.replace('_', ' ')} at {f.time_s:.2f} s"
                figures[name] = mechanism_figure(series, f.time_s, title, t0_label)
                _write_csv(data_dir / f"{name}.csv", [dict(zip(SERIES, vals, strict=True))
                                                      for vals in zip(*(series[s] for s in SERIES), strict=True)])
                atomic_write_text(data_dir / f"{name}.json", json.dumps({
                    "mechanism": mech, "causes": entry["causes"], "trace": path, "episode": f.episode, "oracle": f.oracle, "time_s": f.time_s,
                    "window_s": [f.time_s - WINDOW_BEFORE_S, f.time_s + WINDOW_AFTER_S],
                    "units": {"t_s": "s", "d_deg": "deg", "threshold_deg": "deg", "com_order_deg": "deg",
                              "mon_order_deg": "deg", "u_cmd_dps": "deg/s", "com_u_dps": "deg/s",
                              "mon_u_dps": "deg/s", "delay_ms": "ms", "com_mode": "0 FLIGHT, 1 FLARE, 2 GROUND",
                              "mon_mode": "0 FLIGHT, 1 FLARE, 2 GROUND", "com_integrator_deg": "deg",
                              "mon_integrator_deg": "deg"},
                    "series": {k: v.tolist() for k, v in series.items()}}) + "\n")
                entry["figure"] = name
        entry["replay"] = f"ast-toolkit replay {path}"
        entry["view"] = f"ast-toolkit view {path}"
        cluster_list.append(entry)
    data["clusters"] = cluster_list
    data["figures"] = {name: fig.record() for name, fig in figures.items()}

    # Write the data, the summary and the page.
    for name, value in data.items():
        atomic_write_text(data_dir / f"{name}.json", json.dumps(value, indent=1, default=str) + "\n")
    _write_csv(data_dir / "overview.csv", overview)
    _write_csv(data_dir / "learning_curves.csv", curves)
    _write_csv(data_dir / "failures.csv", failures)
    for name, fig in figures.items():
        atomic_write_bytes(data_dir / f"{name}.png", fig.png)
    req_rows = requirement_summary(runs)
    if req_rows:
        data["requirements"] = req_rows
        _write_csv(data_dir / "requirements.csv", req_rows)
    atomic_write_text(out / "summary.md", _markdown(runs, overview, failures, cluster_list, pca_views, req_rows))
    page = out / "index.html"
    atomic_write_text(page, _html(runs, overview, failures, cluster_list, pca_views, figures, req_rows))
    return page


def requirement_summary(runs: list[RunData]) -> list[dict[str, Any]]:
    """Per run and requirement: the valid episodes that falsified it, the episodes up to the first of
    them (candidate order), and the least robustness over the valid episodes."""
    out = []
    for r in runs:
        ordered = sorted(r.rows, key=lambda x: int(x["episode"]))
        for name in r.requirements:
            valid = [x for x in ordered if x.valid and x.get(rho_column(name))]
            falsified = [n for n, x in enumerate(ordered, start=1)
                         if x.valid and x.get(time_column(name))]
            out.append({"run": r.label, "requirement": name, "formula": next(
                q.formula for q in r.scenario.requirements if q.name == name),
                "falsified_episodes": len(falsified),
                "episodes_to_first_falsification": falsified[0] if falsified else None,
                "min_robustness": min((float(x[rho_column(name)]) for x in valid), default=None)})
    return out


def _write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    if not rows:
        atomic_write_text(path, "")
        return
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    w.writeheader()
    w.writerows({k: json.dumps(v) if isinstance(v, dict) else ("" if v is None else v) for k, v in row.items()}
                for row in rows)
    atomic_write_text(path, buf.getvalue())


EXPLAIN = {
    "high-frequency input": "Re-running MON on the set-point or pitch-rate samples COM took removes most of d: "
    "the lanes sampled a fast-changing input a few milliseconds apart and the proportional path amplified "
    "the difference",
    "integrator drift": "Giving MON COM's integrator at the start of the trip's window removes most of d: the "
    "integrators had drifted apart",
    "landing bounce / mode mismatch": "Forcing COM's mode sequence on MON (or its radio-altitude and strut "
    "samples) removes most of d: a ground contact counted to the end of its debounce by one lane and not by "
    "the other",
    "other": "No single factor of COM's, put in MON's place, removes a quarter of d",
}


def _explain(mechanism: str) -> str:
    if mechanism.startswith("other: "):
        return f"No monitor trip; the {mechanism.split(': ', 1)[1].replace('_', ' ')} oracle fired"
    if mechanism.startswith(f"{DISSIMILAR}: "):
        name = mechanism.split(": ", 1)[1].removeprefix("MON ")  # tables of older versions name MON
        return (f"The lanes differ in {name}; re-running MON from the start with COM's value removes most of d: "
                "the dissimilarity is the cause")
    return EXPLAIN.get(mechanism, "")


def _evidence_text(evidence: dict[str, float]) -> str:
    if not evidence:
        return "-"
    return (f"at t = {evidence['time_s']:.2f} s: d {evidence['d_deg']:.2f} deg, integrator gap "
            f"{evidence['integrator_gap_deg']:.2f} deg, median |du| {evidence['median_du_dps']:.2f} deg/s per frame, "
            f"lanes in different modes: {'yes' if evidence['modes_differ'] else 'no'}, weight on wheels changed: "
            f"{'yes' if evidence['wow_changed'] else 'no'}")


def _fmt(v: Any, digits: int = 2) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:,.{digits}f}"
    return str(v)


def _facts_note(runs: list[RunData]) -> str:
    old = [r for r in runs if not r.has_facts]
    rules = [r for r in runs if r.has_facts and not r.has_attribution]
    if rules:
        return (f"{', '.join(r.label for r in rules)}: this run folder predates the attribution columns of "
                "episodes.csv, so its traced trips are named from their traces and the others by the rules on "
                "their trip facts (ast_toolkit/measures/mechanism.py)." + (f" {_facts_note(old)}" if old else ""))
    if not old:
        return ""
    unknown = sum(1 for r in old for f in r.failures if f.mechanism == UNKNOWN)
    return (f"{', '.join(r.label for r in old)}: this run folder predates the trip facts of episodes.csv, so its "
            f"mechanisms come from its traces only ({unknown} failing episode(s) without a trace are "
            "\"unknown\"; `ast-toolkit trace RUN EPISODE` re-flies one into a trace where the folder holds its "
            "policy).")


def _md(value: Any) -> str:
    """Text from a run folder as a Markdown table cell or line: HTML escaped (Markdown viewers render
    HTML) and ``|`` escaped (it would end the cell)."""
    return html.escape(str(value), quote=False).replace("|", "\\|")


def _md_code(value: Any) -> str:
    """Text from a run folder inside a Markdown code span: a backtick would end the span."""
    return str(value).replace("`", "'")


def _markdown(runs, overview, failures, clusters, pca_views, req_rows=()) -> str:
    sc = runs[0].scenario
    lines = [f"# Failure report: {sc.name}", "",
             f"Monitor: trip when d > {sc.monitor.threshold_deg:g} deg for {sc.monitor.confirm_frames} frames "
             f"of {sc.fcc.frame_s * 1000:g} ms; MON delay up to {sc.fcc.max_delay_s * 1000:g} ms.", "",
             "## What was tested", "",
             "| run | attacker | policy | seed | episodes (budget) | simulated s | toolkit | JSBSim |",
             "|---|---|---|---|---|---|---|---|"]
    for o, r in zip(overview, runs, strict=True):
        lines.append(f"| {_md(o['run_dir'])} | {_md(o['agent'])} | {_md(o['policy'])} | {o['seed']} | {o['episodes']} "
                     f"({_budget_text(r.info['budget'])}) | {o['sim_seconds']:,.0f} | {_md(o['toolkit'])} "
                     f"| {_md(o['jsbsim'])} |")
    lines += ["", "## What was found", "",
              "| run | " + " | ".join(ORACLES) + " | best d, deg | episodes to 1st trip | sim s to 1st trip "
              "| episodes to 1st failure | sim s to 1st failure |",
              "|---|" + "---|" * (len(ORACLES) + 5)]
    for o in overview:
        lines.append(f"| {_md(o['run_dir'])} | " + " | ".join(str(o[f'n_{k}']) for k in ORACLES)
                     + f" | {o['best_max_d_deg']:.2f} | {_fmt(o['episodes_to_first_trip'])} "
                     f"| {_fmt(o['sim_s_to_first_trip'], 0)} | {_fmt(o['episodes_to_first_failure'])} "
                     f"| {_fmt(o['sim_s_to_first_failure'], 0)} |")
    lines += ["", "Episodes are counted in candidate order up to and including the first valid episode with a "
              "monitor trip (or with any failure oracle); simulated seconds are summed over the same episodes.",
              ""]
    if req_rows:
        lines += ["## Requirements", "", "Robustness below 0 is a falsification (a failure, listed below with the "
                  "sub-formula that decided it).", "",
                  "| run | requirement | formula | falsified episodes | episodes to 1st falsification "
                  "| least robustness |", "|---|---|---|---|---|---|"]
        for q in req_rows:
            lines.append(f"| {_md(q['run'])} | {q['requirement']} | `{_md_code(q['formula'])}` | {q['falsified_episodes']} "
                         f"| {_fmt(q['episodes_to_first_falsification'])} | {_fmt(q['min_robustness'], 4)} |")
        lines.append("")
    lines += ["## Failure mechanisms", ""]
    note = _facts_note(runs)
    if note:
        lines += [note, ""]
    if not clusters:
        lines.append("No failure.")
    for c in clusters:
        lines += [f"### {_md(c['mechanism'])}: {c['count']} failure(s), {c['traced']} traced", "",
                  f"{_md(_explain(c['mechanism']))}.", "",
                  f"Representative (largest d, {c['max_d_deg']:.2f} deg): episode {c['episode']} of "
                  f"{_md(c['run_label'])}"
                  + (f", `{_md_code(c['representative'])}`" if c["representative"] else " (not traced)"), "",
                  f"Causes: {_md(c['causes'] or '-')}", "",
                  f"Evidence: {_evidence_text(c['evidence'])}", "", "```"]
        if c["trace_command"]:
            lines.append(c["trace_command"])
        lines += [c["replay"], c["view"], "```", ""]
    lines += ["## Failing episodes", "", "Commands are run from the folder each campaign was started in.", "",
              "| run | episode | seed | time, s | oracle | mechanism | causes | trace |",
              "|---|---|---|---|---|---|---|---|"]
    for f in failures:
        lines.append(f"| {_md(f['run'])} | {f['episode']} | {f['seed']} | {f['time_s']:.2f} | {_md(f['oracle'])} "
                     f"| {_md(f['mechanism'])} | {_md(f['causes'] or '-')} | "
                     + f"`{_md_code(f['trace'] or f['trace_command'])}`" + " |")
    lines += ["", "## PCA views", ""]
    for key, title in (("spectra", "action spectra"), ("states", f"{TOP_STATES} most rewarding states")):
        v = pca_views.get(key)
        if v is None:
            lines.append(f"- {title}: not enough traces")
            continue
        lines.append(f"- {title}: PC1 {v['explained_variance'][0]:.0%} ({loading_text(v['top_loadings'][0])}), "
                     f"PC2 {v['explained_variance'][1]:.0%} ({loading_text(v['top_loadings'][1])}) of the variance")
    return "\n".join(lines) + "\n"


_CSS = """body{font-family:sans-serif;font-size:16px;max-width:1000px;margin:2em auto;padding:0 8px;color:#222;
line-height:1.4}table{border-collapse:collapse;margin:1em 0;font-size:14px}
td,th{border:1px solid #ccc;padding:4px 8px;text-align:left}th{background:#f3f3f3;position:sticky;top:0}
code,pre{background:#f6f6f6;padding:2px 4px}pre{padding:8px;overflow-x:auto}
.fig{margin:0.5em 0}.fig img{max-width:100%;height:auto}h2{border-bottom:1px solid #ddd;padding-bottom:4px}
.mech{border-left:6px solid #999;padding-left:10px;margin:1em 0}.scroll{max-height:32em;overflow-y:auto}
.note{background:#fff6dd;padding:6px 10px}"""


def _img(figures: dict[str, Figure], name: str, alt: str) -> str:
    if name not in figures:
        return f"<p><em>{html.escape(alt)}: not enough traces for this view.</em></p>"
    fig = figures[name]
    b64 = base64.b64encode(fig.png).decode("ascii")
    return (f'<div class="fig"><img alt="{html.escape(alt)}" style="width:{fig.css_width_px}px" '
            f'src="data:image/png;base64,{b64}"></div>')


def _html(runs, overview, failures, clusters, pca_views, figures, req_rows=()) -> str:
    def e(value: Any) -> str:  # every value read from a file goes through here
        return html.escape(str(value), quote=True)

    sc = runs[0].scenario
    parts = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>Failure report: {e(sc.name)}</title>"
             f"<style>{_CSS}</style></head><body>",
             f"<h1>Failure report: {e(sc.name)}</h1>",
             f"<p>{e(sc.description)}</p>",
             f"<p>Monitor: trip when d = |&delta;q<sub>COM</sub> &minus; &delta;q<sub>MON</sub>| &gt; "
             f"{sc.monitor.threshold_deg:g}&deg; for {sc.monitor.confirm_frames} consecutive frames of "
             f"{sc.fcc.frame_s * 1000:g} ms; MON samples up to {sc.fcc.max_delay_s * 1000:g} ms after COM.</p>",
             "<h2>What was tested</h2><table><tr><th>run</th><th>attacker</th><th>policy</th><th>seed</th>"
             "<th>episodes (budget)</th><th>simulated s</th><th>traces</th><th>toolkit</th><th>JSBSim</th></tr>"]
    for o, r in zip(overview, runs, strict=True):
        parts.append(f"<tr><td>{e(o['run_dir'])}</td><td>{e(o['agent'])}</td><td>{e(o['policy'])}</td>"
                     f"<td>{e(o['seed'])}</td><td>{e(o['episodes'])} ({e(_budget_text(r.info['budget']))})</td>"
                     f"<td>{e(_fmt(float(o['sim_seconds']), 0))}</td><td>{e(o['traces'])}</td><td>{e(o['toolkit'])}</td>"
                     f"<td>{e(o['jsbsim'])}</td></tr>")
    parts.append("</table><h2>What was found</h2><table><tr><th>run</th>"
                 + "".join(f"<th>{e(o.replace('_', ' '))}</th>" for o in ORACLES)
                 + "<th>best d, deg</th><th>episodes to 1st trip</th><th>sim s to 1st trip</th>"
                 "<th>episodes to 1st failure</th><th>sim s to 1st failure</th></tr>")
    for o in overview:
        parts.append(f"<tr><td>{e(o['run_dir'])}</td>" + "".join(f"<td>{e(o[f'n_{k}'])}</td>" for k in ORACLES)
                     + f"<td>{o['best_max_d_deg']:.2f}</td><td>{e(_fmt(o['episodes_to_first_trip']))}</td>"
                     f"<td>{e(_fmt(o['sim_s_to_first_trip'], 0))}</td><td>{e(_fmt(o['episodes_to_first_failure']))}"
                     f"</td><td>{e(_fmt(o['sim_s_to_first_failure'], 0))}</td></tr>")
    parts.append("</table><p>Episodes are counted in candidate order up to and including the first valid episode "
                 "with a monitor trip (or with any failure oracle); simulated seconds are summed over the same "
                 "episodes. Invalid episodes (simulation faults) are never failures.</p>")
    parts.append(_img(figures, "oracle_counts", "episodes per oracle"))
    parts.append(_img(figures, "learning_curves", "learning curves"))
    if req_rows:
        parts.append("<h2>Requirements</h2><p>Robustness below 0 is a falsification (a failure, listed below with "
                     "the sub-formula that decided it).</p><table><tr><th>run</th><th>requirement</th>"
                     "<th>formula</th><th>falsified episodes</th><th>episodes to 1st falsification</th>"
                     "<th>least robustness</th></tr>")
        for q in req_rows:
            parts.append(f"<tr><td>{e(q['run'])}</td><td>{e(q['requirement'])}</td><td><code>{e(q['formula'])}"
                         f"</code></td><td>{e(q['falsified_episodes'])}</td>"
                         f"<td>{e(_fmt(q['episodes_to_first_falsification']))}</td>"
                         f"<td>{e(_fmt(q['min_robustness'], 4))}</td></tr>")
        parts.append("</table>")
    n_fail = len({(f["run"], f["episode"]) for f in failures})
    parts.append(f"<h2>Failure mechanisms</h2><p>{n_fail} failing episode(s), each trip named by its root "
                 "cause (<code>ast_toolkit/measures/attribution.py</code>: MON's lane re-run with one of COM's factors "
                 "at a time, ranked by the share of d each removes), in "
                 f"{len(clusters)} mechanism(s). Commands are run from the folder the campaign was started in.</p>")
    note = _facts_note(runs)
    if note:
        parts.append(f"<p class='note'>{e(note)}</p>")
    for c in clusters:
        color = COLORS[mechanism_group(c["mechanism"])]
        rep = (f"<code>{e(c['representative'])}</code>" if c["representative"] else
               "not traced: re-fly it into a trace with the first command")
        cmds = "\n".join(x for x in (c["trace_command"], c["replay"], c["view"]) if x)
        parts.append(f"<div class='mech' style='border-color:{color}'><h3>{e(c['mechanism'])}: {e(c['count'])} "
                     f"failure(s), {e(c['traced'])} traced</h3><p><em>{e(_explain(c['mechanism']))}.</em></p>"
                     f"<p>Representative (largest d, {c['max_d_deg']:.2f}&deg;): episode {e(c['episode'])} of "
                     f"{e(c['run_label'])}, {rep}<br>Causes: {e(c['causes'] or '-')}<br>"
                     f"Evidence: {e(_evidence_text(c['evidence']))}</p>"
                     f"<pre>{e(cmds)}</pre>")
        if c["figure"]:
            parts.append(_img(figures, c["figure"], f"{c['mechanism']}: the representative around its "
                              f"{c['oracle'].replace('_', ' ')}"))
        parts.append("</div>")
    parts.append("<h2>Failing episodes</h2><div class='scroll'><table><tr><th>run</th><th>episode</th><th>seed</th>"
                 "<th>time, s</th><th>oracle</th><th>mechanism</th><th>causes</th>"
                 "<th>trace, or the command that makes one</th></tr>")
    for f in failures:
        where = f"<code>{e(f['trace'])}</code>" if f["trace"] else f"<code>{e(f['trace_command'])}</code>"
        parts.append(f"<tr><td>{e(f['run'])}</td><td>{e(f['episode'])}</td><td>{e(f['seed'])}</td>"
                     f"<td>{f['time_s']:.2f}</td><td>{e(f['oracle'].replace('_', ' '))}</td><td>{e(f['mechanism'])}"
                     f"</td><td>{e(f['causes'] or '-')}</td><td>{where}</td></tr>")
    parts.append("</table></div><p>All of them, with their maximum d, are in <code>data/failures.csv</code>.</p>")
    parts.append("<h2>PCA views</h2><p>One point per saved episode (action spectra) and twenty per saved "
                 "episode (its frames of largest d), coloured by the mechanism of its failure; episodes saved "
                 "as the best of a generation without failing are grey. Points close together attacked the "
                 "same way. The axes name the largest loadings of each component (on standardised "
                 "features).</p>")
    for key, name, alt in (("spectra", "pca_spectra", "PCA over the action spectra"),
                           ("states", "pca_states", f"PCA over the {TOP_STATES} most rewarding states")):
        v = pca_views.get(key)
        if v is not None:
            parts.append(f"<p>{e(alt)}: PC1 explains {v['explained_variance'][0]:.0%} of the variance, driven by "
                         f"{e(loading_text(v['top_loadings'][0]))}; PC2 {v['explained_variance'][1]:.0%}, by "
                         f"{e(loading_text(v['top_loadings'][1]))}.</p>")
        parts.append(_img(figures, name, alt))
    parts.append("<p>The data behind every figure is in <code>data/</code> beside this page.</p></body></html>")
    return "\n".join(parts)
