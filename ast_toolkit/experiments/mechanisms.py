"""``bench mechanisms``: which of the three named failure mechanisms each attacker finds, and how soon.

One campaign per (attacker, seed) on one scenario, in ``RUNS/<scenario>/<attacker>/seed-<s>/``
(:mod:`ast_toolkit.experiments.runner`, which resumes a folder that exists), each stopped once the
three named mechanisms (:data:`NAMED_MECHANISMS`: high-frequency input, integrator drift, landing
bounce / mode mismatch) have all tripped, else at the budget. A trip is named by
:func:`~ast_toolkit.measures.mechanism.classify_row` from its episodes-table row. The budget is in
episodes; the RL attackers get the same simulated time instead (:class:`~.runner.Budget`).

The tables (:func:`mechanisms_markdown`, :func:`write_mechanism_tables`) give, per campaign, the
named mechanisms found and the episodes and simulated seconds up to each one's first trip, and the
other mechanisms that tripped on the way.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from statistics import median
from typing import Any

from ast_toolkit.analysis.contents import slug
from ast_toolkit.campaign import Campaign
from ast_toolkit.experiments.manifest import BenchmarkError
from ast_toolkit.experiments.runner import (
    Budget,
    check_agents,
    fly_each,
    local_evaluator,
    nominal_duration_s,
    sim_seconds,
)
from ast_toolkit.experiments.tables import cell, csv_of
from ast_toolkit.fileio import atomic_write_text
from ast_toolkit.measures.mechanism import BOUNCE, HIGH_FREQUENCY, INTEGRATOR, MissingFacts, classify_row
from ast_toolkit.runfolder import EpisodeRow
from ast_toolkit.scenario import Scenario

#: The three named mechanisms ``bench mechanisms`` looks for, in table order.
NAMED_MECHANISMS = (HIGH_FREQUENCY, INTEGRATOR, BOUNCE)


@dataclass
class MechanismRun:
    """One campaign of ``bench mechanisms``: each named mechanism's first trip (episodes, sim s)."""

    agent: str
    seed: int
    budget: str
    episodes: int
    sim_seconds: float
    first: dict[str, tuple[int, float]] = field(default_factory=dict)
    others: list[str] = field(default_factory=list)

    @property
    def found(self) -> int:
        return sum(m in self.first for m in NAMED_MECHANISMS)


def run_mechanisms(scenario: Scenario, label: str, agents: Sequence[str], budget_episodes: int, seeds: int,
                   runs: Path, workers: int = 1,
                   on_run: Callable[[MechanismRun, int, int], None] | None = None) -> list[MechanismRun]:
    """Fly (or resume) one campaign per (attacker, seed) on ``scenario``, each until the three named
    mechanisms have all tripped or the budget; the run folders are ``RUNS/<label>/<agent>/seed-<s>``.

    Raises:
        AgentError: an unknown attacker.
        BenchmarkError: a budget or a seed count below 1.
        CampaignError: a run folder that cannot be resumed, or holds another campaign.
    """
    check_agents(agents)
    if budget_episodes < 1 or seeds < 1:
        raise BenchmarkError(f"--budget {budget_episodes} --seeds {seeds}: both must be at least 1")
    budget = Budget(budget_episodes, rl_episode_s=nominal_duration_s(scenario))
    results: list[MechanismRun] = []
    total = len(agents) * seeds

    def all_found(rows: Sequence[EpisodeRow]) -> bool:
        found = _first(rows, scenario)
        return all(m in found for m in NAMED_MECHANISMS)

    def done(agent: str, seed: int, camp: Campaign) -> None:
        first = _first(camp.rows, camp.scenario)
        results.append(MechanismRun(agent, seed, budget.describe(scenario, agent), len(camp.rows),
                                    sim_seconds(camp.rows),
                                    {m: (n, s) for m, (n, s, _) in first.items() if m in NAMED_MECHANISMS},
                                    sorted(m for m in first if m not in NAMED_MECHANISMS)))
        if on_run is not None:
            on_run(results[-1], len(results), total)

    fly_each(scenario, agents, seeds, budget, runs, lambda: local_evaluator(scenario, workers), label=label,
             same_search=True, stop=all_found, on_done=done)
    return results


def _first(rows: Sequence[EpisodeRow], scenario: Scenario) -> dict[str, tuple[int, float, EpisodeRow]]:
    """Per mechanism, its first trip: (episodes flown up to it, simulated s up to it, its row)."""
    found: dict[str, tuple[int, float, EpisodeRow]] = {}
    sim_s = 0.0
    for n, row in enumerate(rows, 1):
        sim_s += row.number("duration_s") or 0.0
        if not row.fired("monitor_trip"):
            continue
        try:
            finding = classify_row(row, scenario)
        except MissingFacts:
            continue
        if finding is not None and finding.mechanism not in found:
            found[finding.mechanism] = (n, sim_s, row)
    return found


MECHANISM_COLUMNS = ("attacker", "seed", "budget", "episodes", "sim_seconds", "found",
                     *(f"{slug(m)}_{u}" for m in NAMED_MECHANISMS for u in ("episodes", "sim_s")), "other_mechanisms")


def mechanisms_markdown(results: list[MechanismRun], scenario_label: str, command: str) -> str:
    """The ``bench mechanisms`` report: per attacker, the mechanisms found per seed and the episodes
    (RL attackers: also the simulated s) to each one's first trip."""
    lines = [
        f"# Mechanisms found on `{scenario_label}`",
        "",
        f"Command: `{command}`",
        "",
        "Each campaign stops once the three named mechanisms have all tripped, or at its budget. Found: the named "
        "mechanisms (of 3) whose trip the campaign reached, per seed. Episodes to each mechanism's first trip per "
        "seed (`>` the episodes flown when it never tripped), median over the seeds that reached it; simulated s "
        "in brackets.",
        "",
        "| attacker | budget | found per seed | " + " | ".join(NAMED_MECHANISMS) + " | other mechanisms |",
        "|---|---|---|" + "---|" * len(NAMED_MECHANISMS) + "---|",
    ]
    for agent in dict.fromkeys(r.agent for r in results):
        rs = [r for r in results if r.agent == agent]
        cells = []
        for m in NAMED_MECHANISMS:
            per = ", ".join(f"{r.first[m][0]} [{r.first[m][1]:,.0f} s]" if m in r.first else f"> {r.episodes}"
                            for r in rs)
            hit = [r.first[m][0] for r in rs if m in r.first]
            cells.append(f"{per} (median {cell(median(hit)) if hit else '-'})")
        others = sorted({o for r in rs for o in r.others})
        lines.append(f"| {agent} | {rs[0].budget} | {', '.join(str(r.found) for r in rs)} (of 3) | "
                     + " | ".join(cells) + f" | {'; '.join(others) or '-'} |")
    return "\n".join(lines) + "\n"


def write_mechanism_tables(out: Path, results: list[MechanismRun], scenario_label: str,
                           command: str) -> tuple[Path, ...]:
    """``mechanisms.md`` and ``mechanisms.csv`` (one row per campaign)."""
    rows = []
    for r in results:
        row: dict[str, Any] = {"attacker": r.agent, "seed": r.seed, "budget": r.budget, "episodes": r.episodes,
                               "sim_seconds": round(r.sim_seconds, 3), "found": r.found,
                               "other_mechanisms": "; ".join(r.others)}
        for m in NAMED_MECHANISMS:
            n, s = r.first.get(m, (None, None))
            row[f"{slug(m)}_episodes"] = n
            row[f"{slug(m)}_sim_s"] = None if s is None else round(s, 3)
        rows.append(row)
    out = Path(out)
    return (atomic_write_text(out / "mechanisms.md", mechanisms_markdown(results, scenario_label, command)),
            atomic_write_text(out / "mechanisms.csv", csv_of(MECHANISM_COLUMNS, rows)))
