"""The report's tables and texts, built once as data; :mod:`ast_toolkit.analysis.writers` writes them
as Markdown (``summary.md``) and as HTML (``index.html``).

A :class:`Table` is a title, column headers and rows of cells. A cell, like each piece of a
paragraph (:data:`Text`), is a :class:`Span` that knows whether it is text, code or a link, so each
writer escapes it its own way: every value read from a run folder reaches a page as a Span.
:func:`page` builds every table and text of a report (:class:`Page`); only what the page shows
beside its figures is the HTML writer's own.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

from ast_toolkit.analysis.contents import Report
from ast_toolkit.analysis.features import TOP_STATES, loading_text
from ast_toolkit.analysis.figures import mechanism_group
from ast_toolkit.analysis.rundata import UNKNOWN, RunData
from ast_toolkit.contract import ORACLES
from ast_toolkit.measures.attribution import DISSIMILAR
from ast_toolkit.scenario import Scenario


@dataclass(frozen=True)
class Span:
    """A piece of text of one kind: plain ``text``, ``code`` (a path, a command, a formula) or a
    ``link`` to ``href``."""

    text: str
    kind: Literal["text", "code", "link"] = "text"
    href: str = ""


#: A paragraph: its spans, in order.
Text = tuple[Span, ...]


def text(value: Any) -> Span:
    return Span(str(value))


def code(value: Any) -> Span:
    return Span(str(value), "code")


@dataclass(frozen=True)
class Table:
    """A table of the report, under its own heading, with paragraphs before and after it."""

    title: str
    headers: tuple[str, ...]
    rows: tuple[tuple[Span, ...], ...]
    intro: tuple[Text, ...] = ()
    """paragraphs between the heading and the table"""
    notes: tuple[Text, ...] = ()
    """paragraphs after the table"""

    def __post_init__(self) -> None:
        widths = {len(row) for row in self.rows} - {len(self.headers)}
        if widths:
            raise ValueError(f"table {self.title!r}: rows of {sorted(widths)} cells, {len(self.headers)} headers")


@dataclass(frozen=True)
class MechanismSection:
    """One failure mechanism: its count, what it means, its representative and the commands for it."""

    title: str
    group: str
    """its colour group (:func:`ast_toolkit.analysis.figures.mechanism_group`)"""
    explanation: str
    lines: tuple[Text, ...]
    """the representative, its causes, its evidence"""
    commands: tuple[str, ...]
    figure: str | None
    """the name of the representative's figure, None when it has none"""
    figure_alt: str


@dataclass(frozen=True)
class PcaView:
    """One PCA view: what it found, and its figure (None with too few traces)."""

    title: str
    text: Text
    figure: str | None


@dataclass(frozen=True)
class Page:
    """Every table and text of a report, in page order."""

    scenario: Scenario
    """the first run's: the page's title, description and monitor"""
    tested: Table
    found: Table
    requirements: Table | None
    """None when no run has requirements"""
    mechanisms_intro: Text
    facts_note: Text
    """why some failures are named from traces or not at all; empty when none are"""
    mechanisms: tuple[MechanismSection, ...]
    failures: Table
    pca: tuple[PcaView, ...]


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


def explain(mechanism: str) -> str:
    """What a mechanism means, in a sentence without its full stop ("" for a requirement's)."""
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


def _budget_text(budget: dict[str, Any]) -> str:
    parts = []
    if budget["episodes"]:
        parts.append(f"{budget['episodes']} episodes")
    if budget["sim_seconds"]:
        parts.append(f"{budget['sim_seconds']:,.0f} simulated s")
    return " / ".join(parts) or "none"


def _oracle_text(oracle: str) -> str:
    """An oracle as a reader names it (``hard landing``); a requirement's as its name."""
    return oracle.replace("_", " ") if oracle in ORACLES else oracle


def facts_note(runs: list[RunData]) -> Text:
    """Why the failures of older run folders are named from their traces, or not at all."""
    old = [r for r in runs if not r.has_facts]
    rules = [r for r in runs if r.has_facts and not r.has_attribution]
    note: list[Span] = []
    if rules:
        note.append(text(f"{', '.join(r.label for r in rules)}: this run folder predates the attribution columns "
                         "of episodes.csv, so its traced trips are named from their traces and the others by the "
                         "rules on their trip facts (ast_toolkit/measures/mechanism.py)." + (" " if old else "")))
    if old:
        unknown = sum(1 for r in old for f in r.failures if f.mechanism == UNKNOWN)
        note += [text(f"{', '.join(r.label for r in old)}: this run folder predates the trip facts of episodes.csv, "
                      f"so its mechanisms come from its traces only ({unknown} failing episode(s) without a trace are "
                      "\"unknown\"; "), code("ast-toolkit trace RUN EPISODE"),
                 text(" re-flies one into a trace where the folder holds its policy).")]
    return tuple(note)


def _tested(report: Report) -> Table:
    return Table("What was tested", ("run", "attacker", "policy", "seed", "episodes (budget)", "simulated s", "traces",
                                     "toolkit", "JSBSim"), tuple(
        (text(o["run_dir"]), text(o["agent"]), text(o["policy"]), text(o["seed"]),
         text(f"{o['episodes']} ({_budget_text(r.info['budget'])})"), text(_fmt(float(o["sim_seconds"]), 0)),
         text(o["traces"]), text(o["toolkit"]), text(o["jsbsim"]))
        for o, r in zip(report.overview, report.runs, strict=True)),
        notes=tuple((text(f"{o['run_dir']}: COM runs {o['com_law']} (exposing {o['com_signals'] or 'nothing'}), "
                          f"MON runs {o['mon_law']} (exposing {o['mon_signals'] or 'nothing'}); a trip's attribution "
                          f"evaluates {o['factors'] or 'no factor'}"
                          + (f" (not: {o['factors_skipped']})" if o["factors_skipped"] else "") + "."),)
                    for o in report.overview))


def _found(report: Report) -> Table:
    return Table(
        "What was found",
        ("run", *map(_oracle_text, ORACLES), "best d, deg", "episodes to 1st trip", "sim s to 1st trip",
         "episodes to 1st failure", "sim s to 1st failure"),
        tuple((text(o["run_dir"]), *(text(o[f"n_{k}"]) for k in ORACLES), text(f"{o['best_max_d_deg']:.2f}"),
               text(_fmt(o["episodes_to_first_trip"])), text(_fmt(o["sim_s_to_first_trip"], 0)),
               text(_fmt(o["episodes_to_first_failure"])), text(_fmt(o["sim_s_to_first_failure"], 0)))
              for o in report.overview),
        notes=((text("Episodes are counted in candidate order up to and including the first valid episode with a "
                     "monitor trip (or with any failure oracle); simulated seconds are summed over the same episodes. "
                     "Invalid episodes (simulation faults) are never failures."),),))


def _requirements(report: Report) -> Table | None:
    if not report.requirements:
        return None
    return Table(
        "Requirements", ("run", "requirement", "formula", "falsified episodes", "episodes to 1st falsification",
                         "least robustness"),
        tuple((text(q["run"]), text(q["requirement"]), code(q["formula"]), text(q["falsified_episodes"]),
               text(_fmt(q["episodes_to_first_falsification"])), text(_fmt(q["min_robustness"], 4)))
              for q in report.requirements),
        intro=((text("Robustness below 0 is a falsification (a failure, listed below with the sub-formula that "
                     "decided it)."),),))


def _failures(report: Report) -> Table:
    return Table(
        "Failing episodes", ("run", "episode", "seed", "time, s", "oracle", "mechanism", "causes",
                             "trace, or the command that makes one"),
        tuple((text(f["run"]), text(f["episode"]), text(f["seed"]), text(f"{f['time_s']:.2f}"),
               text(_oracle_text(f["oracle"])), text(f["mechanism"]), text(f["causes"] or "-"),
               code(f["trace"] or f["trace_command"])) for f in report.failures),
        notes=((text("All of them, with their maximum d, are in "), code("data/failures.csv"), text(".")),))


def _mechanism(c: dict[str, Any]) -> MechanismSection:
    where = f"Representative (largest d, {c['max_d_deg']:.2f} deg): episode {c['episode']} of {c['run_label']}, "
    representative = ((text(where), code(c["representative"])) if c["representative"] else
                      (text(where + "not traced: re-fly it into a trace with the first command"),))
    return MechanismSection(
        title=f"{c['mechanism']}: {c['count']} failure(s), {c['traced']} traced",
        group=mechanism_group(c["mechanism"]), explanation=f"{explain(c['mechanism'])}.",
        lines=(representative, (text(f"Causes: {c['causes'] or '-'}"),),
               (text(f"Evidence: {_evidence_text(c['evidence'])}"),)),
        commands=tuple(x for x in (c["trace_command"], c["replay"], c["view"]) if x),
        figure=c["figure"], figure_alt=f"{c['mechanism']}: the representative around its "
                                       f"{c['oracle'].replace('_', ' ')}")


def _pca_view(view: dict[str, Any] | None, title: str, figure: str) -> PcaView:
    if view is None:
        return PcaView(title, (text(f"{title}: not enough traces for this view."),), None)
    var, loads = view["explained_variance"], view["top_loadings"]
    return PcaView(title, (text(f"{title}: PC1 explains {var[0]:.0%} of the variance, driven by "
                                f"{loading_text(loads[0])}; PC2 {var[1]:.0%}, by {loading_text(loads[1])}."),), figure)


def page(report: Report) -> Page:
    """The tables and texts of ``report``."""
    n_fail = len({(f["run"], f["episode"]) for f in report.failures})
    intro = (text(f"{n_fail} failing episode(s), each trip named by its root cause ("),
             code("ast_toolkit/measures/attribution.py"),
             text(": MON's lane re-run with one of COM's factors at a time, ranked by the share of d each removes), "
                  f"in {len(report.clusters)} mechanism(s). Commands are run from the folder each campaign was "
                  "started in."))
    return Page(
        scenario=report.runs[0].scenario, tested=_tested(report), found=_found(report),
        requirements=_requirements(report), mechanisms_intro=intro, facts_note=facts_note(report.runs),
        mechanisms=tuple(_mechanism(c) for c in report.clusters), failures=_failures(report),
        pca=(_pca_view(report.pca_views.get("spectra"), "PCA over the action spectra", "pca_spectra"),
             _pca_view(report.pca_views.get("states"), f"PCA over the {TOP_STATES} most rewarding states",
                       "pca_states")))
