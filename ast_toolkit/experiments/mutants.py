"""``bench mutants``: the mutation score of each attacker on the mutation benchmark.

One campaign per (entry, attacker, seed), in ``RUNS/<entry>/<attacker>/seed-<s>/``
(:mod:`ast_toolkit.experiments.runner`, which resumes a folder that exists), each stopped at its
first monitor trip, else at the budget. The entries flown are every trippable mutant and the
control of the manifest (:mod:`ast_toolkit.experiments.manifest`), or those named. The budget is in
episodes; the RL attackers get the same simulated time instead (:class:`~.runner.Budget`).

The tables are built from the campaigns' episodes-table rows alone (:func:`mutant_scores`,
:func:`mutants_markdown`, :func:`write_mutant_tables`): per attacker, the mutants found (tripped in
at least one seed) over the trippable ones flown, the episodes to the first trip, whether the
false-alarm control tripped, and whether the first trip's root cause (the episodes table's
``cause``, the top factor of the attribution of :mod:`ast_toolkit.measures.attribution`) is the
planted factor.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from statistics import median
from typing import Any

from ast_toolkit.campaign import Campaign
from ast_toolkit.experiments.manifest import NO_FACTOR, Benchmark, BenchmarkError, Entry, check_manifest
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
from ast_toolkit.measures.mechanism import MissingFacts, classify_row
from ast_toolkit.runfolder import EpisodeRow
from ast_toolkit.scenario import Scenario


@dataclass
class MutantRun:
    """One campaign of ``bench mutants``: the first trip, what named it, against the planted factor."""

    entry: str
    planted: str
    agent: str
    seed: int
    budget: str
    episodes: int
    sim_seconds: float
    first_trip_episodes: int | None
    first_trip_sim_s: float | None
    mechanism: str
    cause: str
    best_sustained_d_deg: float

    @property
    def tripped(self) -> bool:
        return self.first_trip_episodes is not None

    @property
    def cause_matches(self) -> str:
        """``yes`` / ``no`` when the first trip's ``cause`` is known, ``-`` otherwise."""
        if not self.tripped or not self.cause:
            return "-"
        return "yes" if self.cause in self.planted.split("+") else "no"


def mutant_entries(bench: Benchmark, only: Sequence[str] | None = None) -> list[Entry]:
    """The entries ``bench mutants`` flies: every trippable mutant, then the control (or those named)."""
    if only:
        chosen = [bench.entry(n) for n in only]
        bad = [e.name for e in chosen if e.role == "default" or (e.role == "mutant" and not e.trippable)]
        if bad:
            raise BenchmarkError(f"--only {','.join(only)}: {', '.join(bad)} not a trippable mutant or the control")
        return chosen
    return [e for e in bench.entries if e.role == "mutant" and e.trippable] + [bench.control]


def run_mutants(bench: Benchmark, agents: Sequence[str], budget_episodes: int, seeds: int, runs: Path,
                workers: int = 1, only: Sequence[str] | None = None,
                on_run: Callable[[MutantRun, int, int], None] | None = None,
                params: dict[str, Any] | None = None) -> list[MutantRun]:
    """Fly (or resume) every campaign of ``bench mutants``, each to its first trip or its budget.

    Args:
        bench: the loaded manifest (checked with :func:`~.manifest.check_manifest` here).
        agents: attacker names.
        budget_episodes: episodes per campaign (RL attackers: that many nominal episodes' simulated s).
        seeds: campaign seeds 0 .. seeds - 1.
        runs: the folder of the run folders.
        workers: rollout processes (1: in this process).
        only: entry names to fly instead of every trippable mutant and the control.
        on_run: called after each campaign with its result, its number and the total.
        params: the attackers' hyper-parameters (``[campaign.params]``) for every campaign, instead of
            the entries' (their defaults).

    Raises:
        AgentError: an unknown attacker.
        BenchmarkError: a bad budget, manifest or entry name.
        CampaignError: a run folder that cannot be resumed, or holds another campaign.
    """
    check_agents(agents)
    if budget_episodes < 1 or seeds < 1:
        raise BenchmarkError(f"--budget {budget_episodes} --seeds {seeds}: both must be at least 1")
    scenarios = check_manifest(bench)
    entries = mutant_entries(bench, only)
    control = scenarios[bench.control.name]
    budget = Budget(budget_episodes, rl_episode_s=nominal_duration_s(control))
    results: list[MutantRun] = []
    total = len(entries) * len(agents) * seeds
    for entry in entries:
        scenario = scenarios[entry.name]
        if params is not None:
            scenario = scenario.with_updates({"campaign.params": params}, source=f"{bench.scenario_path(entry)}")

        def done(agent: str, seed: int, camp: Campaign, entry: Entry = entry, scenario: Scenario = scenario) -> None:
            results.append(_mutant_run(entry, agent, seed, budget.describe(scenario, agent), camp.rows,
                                       camp.scenario))
            if on_run is not None:
                on_run(results[-1], len(results), total)

        fly_each(scenario, agents, seeds, budget, runs, lambda sc=scenario: local_evaluator(sc, workers),
                 label=entry.name, same_search=True, stop=lambda rows: _first_trip(rows) is not None, on_done=done)
    return results


def _first_trip(rows: Sequence[EpisodeRow]) -> tuple[int, float, EpisodeRow] | None:
    """The first trip: (episodes flown up to it, simulated s up to it, its row)."""
    sim_s = 0.0
    for n, row in enumerate(rows, 1):
        sim_s += row.number("duration_s") or 0.0
        if row.fired("monitor_trip"):
            return n, sim_s, row
    return None


def _best_sd(rows: Sequence[EpisodeRow]) -> float:
    """The largest sustained d of the valid episodes, deg (0 without any)."""
    return max((d for r in rows if r.valid and (d := r.number("sustained_d_deg")) is not None), default=0.0)


def _mutant_run(entry: Entry, agent: str, seed: int, budget: str, rows: Sequence[EpisodeRow],
                scenario: Scenario) -> MutantRun:
    first = _first_trip(rows)
    mechanism = cause = ""
    if first is not None:
        try:
            f = classify_row(first[2], scenario)
            mechanism = f.mechanism if f is not None else ""
        except MissingFacts:
            mechanism = "?"
        cause = first[2].get("cause") or ""
    return MutantRun(entry.name, entry.planted, agent, seed, budget, len(rows), sim_seconds(rows),
                     None if first is None else first[0], None if first is None else first[1],
                     mechanism, cause, _best_sd(rows))


MUTANT_COLUMNS = ("entry", "planted", "attacker", "seed", "budget", "episodes", "sim_seconds", "tripped",
                  "episodes_to_first_trip", "sim_s_to_first_trip", "mechanism", "cause", "cause_matches_planted",
                  "best_sustained_d_deg")
SCORE_COLUMNS = ("half", "attacker", "campaigns_tripped", "campaigns", "mutation_score", "score_ci_low",
                 "score_ci_high", "found", "trippable", "episodes_to_first_trip_median", "control_tripped",
                 "control_episodes", "cause_matches")

#: The confidence level of the score's Clopper-Pearson interval.
CONFIDENCE = 0.95


def clopper_pearson(k: int, n: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """The exact (Clopper-Pearson) two-sided interval of a binomial proportion, k successes of n
    (``scipy.stats.binomtest(k, n).proportion_ci(method="exact")``)."""
    from scipy.stats import binomtest

    ci = binomtest(k, n).proportion_ci(confidence_level=confidence, method="exact")
    return float(ci.low), float(ci.high)


def mutant_scores(results: list[MutantRun], bench: Benchmark) -> list[dict[str, Any]]:
    """Per attacker: the mutation score, the campaigns (one per trippable mutant and seed) that
    tripped over those flown, with its Clopper-Pearson interval at :data:`CONFIDENCE`; the mutants
    found (tripped in at least one seed) over the trippable ones flown; the median episodes to the
    first trip over the tripping campaigns; whether the control tripped (and the episodes it flew);
    and how many first trips named a planted factor as their cause (of those with a cause)."""
    out = []
    for agent in dict.fromkeys(r.agent for r in results):
        mine = [r for r in results if r.agent == agent]
        runs = [r for r in mine if r.planted != NO_FACTOR]
        mutants = sorted({r.entry for r in runs})
        found = [m for m in mutants if any(r.tripped for r in runs if r.entry == m)]
        tripped = sum(r.tripped for r in runs)
        low, high = clopper_pearson(tripped, len(runs)) if runs else (None, None)
        efforts = [r.first_trip_episodes for r in runs if r.tripped]
        control = [r for r in mine if r.entry == bench.control.name]
        named = [r for r in runs if r.cause_matches != "-"]
        out.append({
            "half": bench.manifest.half, "attacker": agent, "campaigns_tripped": tripped, "campaigns": len(runs),
            "mutation_score": tripped / len(runs) if runs else None, "score_ci_low": low, "score_ci_high": high,
            "found": len(found), "trippable": len(mutants),
            "episodes_to_first_trip_median": median(efforts) if efforts else None,
            "control_tripped": "-" if not control else ("YES" if any(r.tripped for r in control) else "no"),
            "control_episodes": sum(r.episodes for r in control),
            "cause_matches": f"{sum(r.cause_matches == 'yes' for r in named)}/{len(named)}" if named else "-",
        })
    return out


def mutants_markdown(results: list[MutantRun], bench: Benchmark, command: str) -> str:
    """The ``bench mutants`` report: the score per attacker, then each mutant's campaigns."""
    scores = mutant_scores(results, bench)
    lines = [
        "# Mutation benchmark",
        "",
        f"Command: `{command}`",
        "",
        f"Manifest: `{bench.path.name}`, the benchmark's {bench.manifest.half} half. Each campaign stops at its "
        "first monitor trip or its budget. The mutation score is the share of the campaigns (one per trippable "
        f"mutant and seed) that tripped, with its exact (Clopper-Pearson) {CONFIDENCE:.0%} interval; a mutant is "
        "found when it trips in at least one seed. The "
        "control (identical lanes, no MON delay) must never trip. Mechanism: the first trip's, as "
        "`ast_toolkit.measures.mechanism.classify_row` names it (the root-cause attribution's name; the rules "
        "for a run folder without the attribution's columns); cause: the episodes table's `cause` column (the "
        "top factor of the attribution) against the planted factor, `-` where the table has none.",
        "",
        f"| attacker | mutation score (campaigns) | {CONFIDENCE:.0%} interval | mutants found | episodes to 1st trip "
        "(median) | control tripped | cause = planted |",
        "|---|---|---|---|---|---|---|",
    ]
    for s in scores:
        if s["mutation_score"] is None:
            score = interval = found = "-"
        else:
            score = f"{s['campaigns_tripped']}/{s['campaigns']} = {s['mutation_score']:.0%}"
            interval = f"{s['score_ci_low']:.0%} to {s['score_ci_high']:.0%}"
            found = f"{s['found']}/{s['trippable']}"
        control = s["control_tripped"] if s["control_tripped"] == "-" else \
            f"{s['control_tripped']} ({s['control_episodes']} episodes)"
        lines.append(f"| {s['attacker']} | {score} | {interval} | {found} | {cell(s['episodes_to_first_trip_median'])} "
                     f"| {control} | {s['cause_matches']} |")
    lines += ["", "| mutant | planted | attacker | budget | found | episodes to 1st trip per seed | median "
              "| mechanism (1st trip) | cause (1st trip) | cause = planted | best sustained d, deg |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    by_key: dict[tuple[str, str], list[MutantRun]] = {}
    for r in results:
        by_key.setdefault((r.entry, r.agent), []).append(r)
    for (entry, agent), rs in by_key.items():
        per_seed = ", ".join(str(r.first_trip_episodes) if r.tripped else f"> {r.episodes}" for r in rs)
        tripped = [r for r in rs if r.tripped]
        first = tripped[0] if tripped else None
        lines.append(
            f"| {entry} | {rs[0].planted} | {agent} | {rs[0].budget} | {'yes' if tripped else 'no'} | {per_seed} "
            f"| {cell(median(r.first_trip_episodes for r in tripped)) if tripped else '-'} "
            f"| {first.mechanism if first else '-'} | {(first.cause or '-') if first else '-'} "
            f"| {first.cause_matches if first else '-'} | {max(r.best_sustained_d_deg for r in rs):.2f} |")
    return "\n".join(lines) + "\n"


def write_mutant_tables(out: Path, results: list[MutantRun], bench: Benchmark, command: str) -> tuple[Path, ...]:
    """``mutants.md``, ``mutants.csv`` (one row per campaign) and ``mutants_score.csv`` (per attacker)."""
    rows = [{"entry": r.entry, "planted": r.planted, "attacker": r.agent, "seed": r.seed, "budget": r.budget,
             "episodes": r.episodes, "sim_seconds": round(r.sim_seconds, 3), "tripped": int(r.tripped),
             "episodes_to_first_trip": r.first_trip_episodes,
             "sim_s_to_first_trip": None if r.first_trip_sim_s is None else round(r.first_trip_sim_s, 3),
             "mechanism": r.mechanism, "cause": r.cause, "cause_matches_planted": r.cause_matches,
             "best_sustained_d_deg": round(r.best_sustained_d_deg, 4)} for r in results]
    out = Path(out)
    return (atomic_write_text(out / "mutants.md", mutants_markdown(results, bench, command)),
            atomic_write_text(out / "mutants.csv", csv_of(MUTANT_COLUMNS, rows)),
            atomic_write_text(out / "mutants_score.csv", csv_of(SCORE_COLUMNS, mutant_scores(results, bench))))
