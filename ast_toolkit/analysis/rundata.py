"""A run folder as the report reads it: its files checked once, and every failing episode named.

Each failing episode is named by :func:`name_failures`, the one owner of the rule (the report and
``compare`` both call it), the first that holds:

1. its row of ``episodes.csv``: the trip's root cause (``mechanism``, ``cause``, ``causes``, the
   counterfactual attribution of :mod:`ast_toolkit.measures.attribution`), or a failure without a
   trip by the oracle that fired first;
2. a trip in a folder written before those columns: the attribution of its trace where traced,
   else the rules on its ``trip_*`` facts (:func:`ast_toolkit.measures.mechanism.classify_row`);
3. a trip in a folder written before the facts too: its trace, else nothing (the report calls it
   :data:`UNKNOWN`).

Each falsified requirement of a valid episode is a failure too, named by the requirement.
"""

from __future__ import annotations

import re
import tomllib
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path, PurePath
from typing import Any, Literal

from ast_toolkit.measures.facts import FACT_COLUMNS
from ast_toolkit.measures.mechanism import (
    ATTRIBUTION_COLUMNS,
    Finding,
    MissingFacts,
    classify,
    classify_row,
    first_failure,
    row_failed,
    row_times,
)
from ast_toolkit.requirements import by_column, rho_column, time_column
from ast_toolkit.runfolder import (
    EPISODES_FILE,
    GENERATIONS_FILE,
    ORACLE_COLUMNS,
    RUN_FILES,
    SCENARIO_FILE,
    EpisodeRow,
    RunFolderError,
    check_no_links,
    read_episodes,
    read_generations,
    read_run_json,
)
from ast_toolkit.scenario import Scenario, ScenarioError, scenario_from_dict
from ast_toolkit.traces import Trace, TraceError, read_trace

UNKNOWN = "unknown (no trace, no trip facts)"

Source = Literal["table", "trace", ""]


class ReportError(ValueError):
    """A run folder that cannot be reported on (missing or corrupt file); names the file."""


@dataclass(frozen=True)
class NamedFailure:
    """A failing episode's row and its name: the finding, and where it came from."""

    row: EpisodeRow
    finding: Finding | None
    """None when neither the table nor a trace names it"""
    source: Source
    """``"table"`` (the attribution or trip facts of episodes.csv), ``"trace"``, or ``""`` (unnamed)"""


def name_failures(rows: Iterable[EpisodeRow], scenario: Scenario,
                  trace_finding: Callable[[str], Finding | None]) -> list[NamedFailure]:
    """Name each failing episode of ``rows`` (valid, a failure oracle fired), in table order, by the
    rule of the module docstring.

    Args:
        rows: episodes.csv's rows.
        scenario: the run's scenario.
        trace_finding: a trace's path relative to the run folder -> its finding
            (:func:`ast_toolkit.measures.mechanism.classify` on it), or None where it has none.
    """
    named = []
    for row in rows:
        if not row_failed(row):
            continue
        source: Source = "table"
        try:
            finding = classify_row(row, scenario)
        except MissingFacts:
            finding = trace_finding(row.trace) if row.trace else None
            source = "trace" if finding is not None else ""
        else:
            # A trip the rules named in a table from before the attribution: its trace's attribution.
            if (finding is not None and finding.oracle == "monitor_trip" and finding.cause is None
                    and not row.get("causes") and row.trace):
                from_trace = trace_finding(row.trace)
                if from_trace is not None:
                    finding, source = from_trace, "trace"
        named.append(NamedFailure(row, finding, source))
    return named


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
    source: str
    """``"table"`` (the attribution or trip facts of episodes.csv), ``"trace"``, or ``""`` (unknown)"""
    trace: str | None
    """the trace's path relative to the run folder, None if not traced"""
    finding: Finding | None
    detail: str = ""
    """a falsified requirement's deciding sub-formula and robustness"""


@dataclass
class RunData:
    """A run folder, read and checked by :func:`load_run`."""

    path: Path
    info: dict[str, Any]
    """run.json"""
    scenario: Scenario
    rows: list[EpisodeRow]
    generations: list[dict[str, str]]
    traces: list[Trace] = field(default_factory=list)
    findings: dict[str, Finding] = field(default_factory=dict)
    """trace path -> finding, for the traces of failing episodes"""
    failures: list[Failure] = field(default_factory=list)
    has_facts: bool = True
    has_attribution: bool = True
    requirements: tuple[str, ...] = ()
    """the names of the scenario's requirements the table holds, in order"""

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


def _check_number(row: EpisodeRow, key: str, where: Path) -> None:
    try:
        row.number(key)
    except ValueError:
        raise ReportError(f"{where}: episode {row.get('episode')!r}: {key} is {row[key]!r}, "
                          "expected a number") from None


def _max_d_deg(row: EpisodeRow) -> float:
    value = row.number("max_d_deg")
    return 0.0 if value is None else value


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
            _check_number(row, key, path / EPISODES_FILE)
        if row.trace and (PurePath(row.trace).is_absolute() or ".." in PurePath(row.trace).parts):
            raise ReportError(f"{path / EPISODES_FILE}: trace {row.trace!r} is not a path inside the run folder")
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
    for rel in sorted({r.trace for r in rows if r.trace}):
        try:
            trace = read_trace(path / rel)
        except TraceError as err:
            raise ReportError(str(err)) from None
        run.traces.append(trace)
        if any(v is not None for k, v in trace.summary["oracles"].items() if k != "sim_fault"):
            finding = classify(trace.__getitem__, trace.events, scenario, trace.trim_elevator_deg)
            run.findings[str(trace.path)] = by_rel[rel] = finding
    for named in name_failures(rows, scenario, by_rel.get):
        row, finding = named.row, named.finding
        times = row_times(row)
        oracle = finding.oracle if finding is not None else (
            "monitor_trip" if times["monitor_trip"] is not None else first_failure(times))
        run.failures.append(Failure(
            episode=row.episode, seed=row.seed, generation=row.generation, oracle=oracle,
            time_s=float(times[oracle]), max_d_deg=_max_d_deg(row),
            mechanism=finding.mechanism if finding is not None else UNKNOWN, source=named.source, trace=row.trace,
            finding=finding))
    for row in rows:
        if not row.valid:
            continue
        for name in run.requirements:
            t_s = row.number(time_column(name))
            if t_s is None:
                continue
            rho = row.number(rho_column(name))
            run.failures.append(Failure(
                episode=row.episode, seed=row.seed, generation=row.generation,
                oracle=f"requirement:{name}", time_s=t_s, max_d_deg=_max_d_deg(row),
                mechanism=f"requirement: {name}", source="table", trace=row.trace, finding=None,
                detail=f"decided by {row.get(by_column(name)) or '?'}, robustness {rho:.4g}"))
    run.failures.sort(key=lambda f: (f.episode, f.oracle.startswith("requirement:")))
    return run
