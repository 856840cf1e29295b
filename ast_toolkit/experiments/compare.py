"""Compare attackers over seeds at one budget: the table of the seeds' papers and ARCH-COMP.

``compare`` runs one campaign per (attacker, seed) into ``OUT/<attacker>/seed-<s>/`` with
:mod:`ast_toolkit.experiments.runner` (a finished run is kept, an interrupted one resumed, so the
command itself can be interrupted and run again), then summarises the run folders. Per attacker,
over the seeds, in the manner of the ARCH-COMP falsification protocol (success rate, and the
effort to the first falsification over the successful runs):

* ``tripped``: share of seeds whose campaign tripped the monitor at least once, with its exact
  (Clopper-Pearson) 95 % interval;
* ``episodes to first trip`` and ``sim s to first trip``: mean and median over the seeds that
  tripped (episodes counted in candidate order, simulated seconds summed in the same order);
* ``episodes to first trip, all seeds``: the median over every seed, a seed that never tripped
  counted as censored at its budget (more than the episodes it flew, ranked above every seed that
  tripped), with the distribution-free interval of order statistics [x_(j), x_(n+1-j)] for the
  largest j whose coverage 1 - 2 P(Bin(n, 1/2) <= j - 1) is at least 95 % (j = 1 when no j reaches
  it; the coverage reached is given). A censored bound reads "> B";
* ``mechanisms``: distinct failure mechanisms per seed (mean) and over all seeds, and their names:
  every failing episode named by :mod:`ast_toolkit.measures.mechanism`, a trip by its root cause
  (the counterfactual attribution of :mod:`ast_toolkit.measures.attribution` that ``episodes.csv`` records;
  in run folders from before it, the attribution of its trace where traced, else the rules on its
  trip facts; in folders from before those, its trace, and untraced trips are left out);
* ``causes``: the trips of all seeds counted by their top factor (``sample:u``,
  ``state:integrator``, ``modes``, ``param:<name>``, ...; ``rules`` for trips named by the rules);
* ``failures``: mean number of episodes with any oracle fired, per seed;
* ``best d``: median over seeds of the largest discrepancy reached, deg;
* ``coverage``: mean number of behaviour-space cells visited per seed (the grid of
  :mod:`ast_toolkit.measures.behaviour`: 4 descriptors x 5 bins = 625 cells), and the cells of all seeds;
* ``failing cells``: the same for the cells of the episodes in which any failure oracle fired
  (distinct failures, in behaviour terms).

With ``[[requirements]]`` in the scenario, a second table, ARCH-COMP's for requirements, one row per
(attacker, requirement, and "any": any of them): the falsification rate over the seeds (a seed
falsifies a requirement when a valid episode has a negative robustness for it), with its
Clopper-Pearson interval, and the mean and median episodes to the first falsification over the
seeds that falsified it (episodes in candidate order) (:func:`requirements_table`,
``compare_requirements.csv``).

The budget (:class:`~ast_toolkit.experiments.runner.Budget`) is one of two kinds, the same for
every campaign: episodes, or environment steps (frames of ``fcc.frame_s``; the campaign's
``sim_seconds`` budget), which is fair between attackers whose episodes end early (a trip stops
the episode) and those whose episodes do not.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from statistics import mean, median

from scipy.stats import binom, binomtest

from ast_toolkit.campaign import Campaign
from ast_toolkit.evaluation.local import make_evaluator
from ast_toolkit.experiments.runner import Budget, fly_each, run_dir_for
from ast_toolkit.experiments.tables import cell, csv_of
from ast_toolkit.fileio import atomic_write_text
from ast_toolkit.measures.behaviour import covered_cells, failing_cells
from ast_toolkit.measures.mechanism import Finding, classify
from ast_toolkit.requirements import time_column
from ast_toolkit.runfolder import SCENARIO_FILE, EpisodeRow, read_episodes, read_run_json
from ast_toolkit.scenario import Scenario, ScenarioError, load_scenario

TABLE_COLUMNS = ("attacker", "policy", "seeds", "tripped", "episodes_to_trip_mean", "episodes_to_trip_median",
                 "sim_s_to_trip_mean", "sim_s_to_trip_median", "failures_mean", "best_d_median_deg",
                 "coverage_mean", "coverage_union", "failing_cells_mean", "failing_cells_union",
                 "tripped_seeds", "tripped_ci_low", "tripped_ci_high", "episodes_to_trip_median_all",
                 "episodes_to_trip_ci_low", "episodes_to_trip_ci_high", "episodes_to_trip_ci_coverage",
                 "mechanisms_mean", "mechanisms_union", "mechanisms", "causes")
CONFIDENCE = 0.95


def clopper_pearson(successes: int, trials: int, level: float = CONFIDENCE) -> tuple[float, float]:
    """The exact (Clopper-Pearson) interval on a success rate."""
    ci = binomtest(successes, trials).proportion_ci(confidence_level=level, method="exact")
    return float(ci.low), float(ci.high)


@dataclass(frozen=True)
class Censored:
    """A seed that never tripped: its effort is more than ``at`` (its budget)."""

    at: float

    def __str__(self) -> str:
        return f"> {self.at:g}"


def median_ci(values: list[float | Censored], level: float = CONFIDENCE
              ) -> tuple[float | Censored, float | Censored, float | Censored, float]:
    """Median and distribution-free interval of order statistics, right-censored values ranked last.

    Returns (median, low, high, coverage): the interval is [x_(j), x_(n+1-j)] for the largest j
    whose coverage 1 - 2 P(Bin(n, 1/2) <= j - 1) is at least ``level`` (j = 1 when none is).
    A value that depends on a censored one is that :class:`Censored` (the largest budget).
    """
    n = len(values)
    observed = sorted(v for v in values if not isinstance(v, Censored))
    censored = [v for v in values if isinstance(v, Censored)]
    top = Censored(max(c.at for c in censored)) if censored else None

    def x(i: int) -> float | Censored:  # the i-th order statistic, 1-based
        return observed[i - 1] if i <= len(observed) else top

    j = 1
    for cand in range(1, n // 2 + 1):
        if 1.0 - 2.0 * float(binom.cdf(cand - 1, n, 0.5)) >= level:
            j = cand
    coverage = 1.0 - 2.0 * float(binom.cdf(j - 1, n, 0.5))
    mid = [x((n + 1) // 2)] if n % 2 else [x(n // 2), x(n // 2 + 1)]
    med = top if any(isinstance(m, Censored) for m in mid) else sum(mid) / len(mid)
    return med, x(j), x(n + 1 - j), coverage


def run_findings(run_dir: Path) -> list[Finding]:
    """The Findings of a run folder's failing episodes, in table order (see ``mechanisms`` in the
    module docstring for where each name comes from); a trace that cannot be read names nothing."""
    from ast_toolkit.analysis.rundata import name_failures
    from ast_toolkit.traces import TraceError, read_trace

    try:
        scenario = load_scenario(run_dir / SCENARIO_FILE)
    except ScenarioError:
        return []

    def from_trace(rel: str) -> Finding | None:
        try:
            tr = read_trace(run_dir / rel)
        except TraceError:
            return None
        return classify(tr.__getitem__, tr.events, scenario, tr.trim_elevator_deg)

    named = name_failures(read_episodes(run_dir)[0], scenario, from_trace)
    return [n.finding for n in named if n.finding is not None]


def run_mechanisms(run_dir: Path) -> set[str]:
    """The distinct mechanisms of a run folder's failing episodes."""
    return {f.mechanism for f in run_findings(run_dir)}


def run_all(scenario: Scenario, agents: list[str], seeds: int, budget: Budget, out: Path, workers: int = 0,
            on_run: Callable[[str, int, Campaign], None] | None = None) -> None:
    """Fly every (attacker, seed) campaign that is not finished yet, to the budget, into
    ``OUT/<attacker>/seed-<s>/`` (:func:`~ast_toolkit.experiments.runner.fly_each`: a campaign
    finished at this budget is left unopened, another one resumed); ``on_run`` is called before
    each campaign flies, on ``workers`` processes of the scenario's backend."""
    c = scenario.campaign
    fly_each(scenario, agents, seeds, budget, out, lambda: make_evaluator(scenario, workers, c.backend, c.address),
             keep_finished=True, on_start=on_run)


def summarise(out: Path, agents: list[str], seeds: int) -> list[dict[str, object]]:
    """One row per attacker (TABLE_COLUMNS), from the run folders alone."""
    table = []
    for agent in agents:
        infos, cover, union, failing, failing_union = [], [], set(), [], set()
        mechanisms: list[set[str]] = []
        causes: Counter[str] = Counter()
        for seed in range(seeds):
            d = run_dir_for(out, agent, seed)
            infos.append(read_run_json(d))
            rows = read_episodes(d)[0]
            cells, bad = covered_cells(rows), failing_cells(rows)
            cover.append(len(cells))
            union |= cells
            failing.append(len(bad))
            failing_union |= bad
            findings = run_findings(d)
            mechanisms.append({f.mechanism for f in findings})
            causes.update(f.cause or "rules" for f in findings if f.oracle == "monitor_trip")
        trips = [i["first_trip"] for i in infos if i["first_trip"] is not None]
        low, high = clopper_pearson(len(trips), seeds)
        efforts = [Censored(i["episodes"]) if i["first_trip"] is None else i["first_trip"]["episodes"] for i in infos]
        med, e_low, e_high, coverage = median_ci(efforts)
        every = set().union(*mechanisms)
        table.append({
            "attacker": agent,
            "policy": infos[0]["policy"],
            "seeds": seeds,
            "tripped": len(trips) / seeds,
            "episodes_to_trip_mean": mean(t["episodes"] for t in trips) if trips else None,
            "episodes_to_trip_median": median(t["episodes"] for t in trips) if trips else None,
            "sim_s_to_trip_mean": mean(t["sim_seconds"] for t in trips) if trips else None,
            "sim_s_to_trip_median": median(t["sim_seconds"] for t in trips) if trips else None,
            "failures_mean": mean(i["failures"] for i in infos),
            "best_d_median_deg": median(i["best_max_d_deg"] for i in infos),
            "coverage_mean": mean(cover),
            "coverage_union": len(union),
            "failing_cells_mean": mean(failing),
            "failing_cells_union": len(failing_union),
            "tripped_seeds": len(trips),
            "tripped_ci_low": low,
            "tripped_ci_high": high,
            "episodes_to_trip_median_all": med,
            "episodes_to_trip_ci_low": e_low,
            "episodes_to_trip_ci_high": e_high,
            "episodes_to_trip_ci_coverage": coverage,
            "mechanisms_mean": mean(len(m) for m in mechanisms),
            "mechanisms_union": len(every),
            "mechanisms": "; ".join(sorted(every)),
            "causes": "; ".join(f"{k} {n}" for k, n in sorted(causes.items(), key=lambda kv: (-kv[1], kv[0]))),
        })
    return table


#: The columns of compare_requirements.csv.
REQUIREMENT_TABLE_COLUMNS = ("attacker", "requirement", "seeds", "falsified_seeds", "falsification_rate",
                             "rate_ci_low", "rate_ci_high", "episodes_to_falsify_mean", "episodes_to_falsify_median")


def first_falsification(rows: list[EpisodeRow], names: tuple[str, ...]) -> int | None:
    """Episodes (in candidate order, counted from 1) up to the first valid one that falsified any of
    the requirements ``names`` (its ``req_<name>_s`` cell set), or None."""
    for n, row in enumerate(sorted(rows, key=lambda r: r.episode), start=1):
        if row.valid and any(row.get(time_column(name)) for name in names):
            return n
    return None


def requirements_table(out: Path, agents: list[str], seeds: int, names: tuple[str, ...]) -> list[dict[str, object]]:
    """One row per (attacker, requirement) and per attacker for "any" requirement
    (REQUIREMENT_TABLE_COLUMNS), from the run folders' episodes tables; empty without requirements."""
    if not names:
        return []
    table: list[dict[str, object]] = []
    for agent in agents:
        runs = [read_episodes(run_dir_for(out, agent, seed))[0] for seed in range(seeds)]
        for label, which in [*((n, (n,)) for n in names), ("any", names)]:
            efforts = [e for e in (first_falsification(rows, which) for rows in runs) if e is not None]
            low, high = clopper_pearson(len(efforts), seeds)
            table.append({
                "attacker": agent, "requirement": label, "seeds": seeds, "falsified_seeds": len(efforts),
                "falsification_rate": len(efforts) / seeds, "rate_ci_low": low, "rate_ci_high": high,
                "episodes_to_falsify_mean": mean(efforts) if efforts else None,
                "episodes_to_falsify_median": median(efforts) if efforts else None,
            })
    return table


def requirements_markdown(table: list[dict[str, object]]) -> str:
    """The requirements table as Markdown (ARCH-COMP falsification: rate, mean and median episodes)."""
    lines = ["## Requirements (ARCH-COMP falsification)", "",
             "Falsified: the seeds with a valid episode of negative robustness, with the exact (Clopper-Pearson) "
             "95 % interval; episodes to falsify: the simulations up to the first falsification, mean / median "
             "over the seeds that falsified the requirement; any: the first falsification of any requirement.", "",
             "| attacker | requirement | falsified (95 % CI) | episodes to falsify (mean / median) |",
             "|---|---|---|---|"]
    for r in table:
        lines.append(f"| {r['attacker']} | {r['requirement']} | {r['falsified_seeds']}/{r['seeds']} = "
                     f"{r['falsification_rate']:.0%} [{r['rate_ci_low']:.0%}, {r['rate_ci_high']:.0%}] "
                     f"| {cell(r['episodes_to_falsify_mean'])} / {cell(r['episodes_to_falsify_median'])} |")
    return "\n".join(lines) + "\n"


def to_markdown(table: list[dict[str, object]], scenario: Scenario, budget: Budget) -> str:
    lines = [
        f"# Attackers compared on `{scenario.name}`",
        "",
        f"{table[0]['seeds'] if table else 0} seeds per attacker, budget {budget.describe(scenario)} each. Trips: "
        f"the monitor (d > {scenario.monitor.threshold_deg:g} deg for {scenario.monitor.confirm_frames} frames). "
        "Tripped: the seeds that tripped, with the exact (Clopper-Pearson) 95 % interval on the success rate. "
        "Episodes to the first trip, all seeds: the median over every seed, a seed that never tripped counted as "
        "censored at its budget (more than the episodes it flew, ranked above every seed that tripped), and the "
        "distribution-free interval of order statistics [x_(j), x_(n+1-j)], j the largest whose coverage "
        "1 - 2 P(Bin(n, 1/2) <= j - 1) is at least 95 % (j = 1 when none is; the coverage reached is given); "
        "a censored bound reads \"> B\". Mean / median over the seeds that tripped only. Mechanisms: distinct failure "
        "mechanisms per seed (mean) and over all seeds, every failing episode named by its root cause (the "
        "counterfactual attribution of ast_toolkit/measures/attribution.py); the mechanisms and the trips' top causes of all "
        "seeds are listed below the table. "
        "Coverage in cells of the 625-cell behaviour grid, "
        "failing cells the cells of the episodes in which any oracle fired.",
        "",
        "| attacker | policy | tripped (95 % CI) | episodes to 1st trip, all seeds: median [interval, coverage] "
        "| episodes to 1st trip (mean / median) | sim s to 1st trip (mean / median) "
        "| failures / seed | mechanisms / seed (all seeds) "
        "| best d, deg (median) | coverage / seed (all seeds) | failing cells / seed (all seeds) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in table:
        lines.append(
            f"| {r['attacker']} | {r['policy']} | {r['tripped_seeds']}/{r['seeds']} = {r['tripped']:.0%} "
            f"[{r['tripped_ci_low']:.0%}, {r['tripped_ci_high']:.0%}] "
            f"| {cell(r['episodes_to_trip_median_all'])} [{cell(r['episodes_to_trip_ci_low'])}, "
            f"{cell(r['episodes_to_trip_ci_high'])}; {r['episodes_to_trip_ci_coverage']:.1%}] "
            f"| {cell(r['episodes_to_trip_mean'])} / {cell(r['episodes_to_trip_median'])} "
            f"| {cell(r['sim_s_to_trip_mean'], 0)} / {cell(r['sim_s_to_trip_median'], 0)} "
            f"| {cell(r['failures_mean'])} | {cell(r['mechanisms_mean'])} ({r['mechanisms_union']}) "
            f"| {cell(r['best_d_median_deg'], 2)} "
            f"| {cell(r['coverage_mean'])} ({r['coverage_union']}) "
            f"| {cell(r['failing_cells_mean'])} ({r['failing_cells_union']}) |"
        )
    lines.append("")
    for r in table:
        lines.append(f"- {r['attacker']}: mechanisms {r['mechanisms'] or '-'}; trips by top cause {r['causes'] or '-'}")
    return "\n".join(lines) + "\n"


def write_tables(out: Path, table: list[dict[str, object]], scenario: Scenario, budget: Budget,
                 req_table: list[dict[str, object]] | None = None) -> tuple[Path, Path]:
    """compare.csv and compare.md (with ``req_table``, the requirements table too: in compare.md and
    compare_requirements.csv)."""
    csv_path = atomic_write_text(Path(out) / "compare.csv", csv_of(TABLE_COLUMNS, table))
    md = to_markdown(table, scenario, budget)
    if req_table:
        md += "\n" + requirements_markdown(req_table)
        atomic_write_text(Path(out) / "compare_requirements.csv", csv_of(REQUIREMENT_TABLE_COLUMNS, req_table))
    md_path = atomic_write_text(Path(out) / "compare.md", md)
    return md_path, csv_path
