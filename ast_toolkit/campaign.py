"""Campaigns: an attacker, an evaluator and a run folder, generation after generation.

A generation is: ``agent.ask()`` -> one policy per candidate -> rollouts (the evaluator) ->
fitness -> ``agent.tell()`` -> the run folder updated. Candidate number i of the campaign (counted
from 0 over all generations) flies episode seed ``episode_seed(campaign seed, i)``, so the results
do not depend on the number of workers or the order they finish in.

The run folder (every file written atomically, so an interruption at any moment leaves it
consistent; ``--resume`` continues from the last completed generation and ends with the same
files as an uninterrupted run)::

    scenario.toml      the resolved scenario, command-line overrides included
    run.json           what ran (attacker, parameterisation, seed, versions) and its status
    episodes.csv       one row per episode (COLUMNS below)
    generations.csv    one row per generation: budget used, best and mean fitness, trips, metrics
    best.json          the best candidates so far (parameters, policy spec, fitness), and each
                       candidate group's best (LEADS: one per skill)
    checkpoint.json    the attacker's state and the campaign's counters after the last generation
    timing.json        wall-clock seconds of the generations, and of the trace writing among them
    traces/            saved episodes: MCAP traces of failures and of each generation's best (and
                       of each candidate group's best, the group in the trace's metadata)
"""

from __future__ import annotations

import csv
import io
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jsbsim
import numpy as np

import ast_toolkit
from ast_toolkit.agents.base import Agent, Result, make_agent
from ast_toolkit.agents.params import Parameterisation, parameterisation
from ast_toolkit.behaviour import DESCRIPTORS, coverage_cell, descriptors
from ast_toolkit.candidates import append_candidates, truncate_candidates
from ast_toolkit.evaluate import Evaluator, Outcome, Task, make_evaluator
from ast_toolkit.fileio import atomic_write_text
from ast_toolkit.mechanism_facts import FACT_COLUMNS, episode_fact_row
from ast_toolkit.scenario import Scenario, ScenarioError, load_scenario
from ast_toolkit.sim.episode import ORACLES, Episode
from ast_toolkit.traces import write_trace


class CampaignError(ValueError):
    """A user error about a campaign or its run folder (exit code 2 at the command line)."""


def sustained_d(d_deg: np.ndarray, frames: int) -> float:
    """The largest d held for ``frames`` consecutive frames: max over k of min(d[k-frames+1 .. k])."""
    if d_deg.size < frames:
        return 0.0
    return float(np.lib.stride_tricks.sliding_window_view(d_deg, frames).min(axis=1).max())


#: Fitness functions by name: (episode, scenario) -> float, higher is more of an attack.
OBJECTIVES: dict[str, Callable[[Episode, Scenario], float]] = {
    "sustained_d": lambda ep, sc: sustained_d(ep["d_deg"], sc.monitor.confirm_frames),
    "return": lambda ep, sc: ep.total_return,
    "max_d": lambda ep, sc: ep.max_d_deg,
    "trip": lambda ep, sc: 1.0 if ep.oracles["monitor_trip"] else 0.0,
}

COLUMNS = (
    ("episode", "generation", "seed", "fitness", "valid", "error", "return", "max_d_deg", "sustained_d_deg",
     "max_d_time_s", "duration_s", "end_reason", "touchdown_sink_fps", "bounces")
    + tuple(f"{o}_s" for o in ORACLES)
    + DESCRIPTORS
    + ("trace",)
    + FACT_COLUMNS  # the facts the mechanism rules read at a trip (ast_toolkit.mechanism_facts)
)
GENERATION_COLUMNS = ("generation", "episodes", "sim_seconds", "best_fitness", "mean_fitness", "failures",
                      "trips", "metrics")


#: The scenario keys ``--resume`` may change: the budget and where the rollouts fly, never the search.
RESUMABLE_KEYS = ("campaign.episodes", "campaign.sim_seconds", "campaign.workers", "campaign.backend",
                  "campaign.address")


def episode_seed(campaign_seed: int, index: int) -> int:
    """The episode seed of candidate ``index`` of a campaign seeded ``campaign_seed``."""
    return int(np.random.SeedSequence([campaign_seed, index]).generate_state(1)[0])


def _fmt(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, bool):
        return "1" if value else "0"
    return str(value)


def _csv(columns: tuple[str, ...], rows: list[dict[str, str]]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    return buf.getvalue()


def _read_csv(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


@dataclass
class Progress:
    """What the campaign reports after each generation (the CLI draws it)."""

    generation: int
    episodes: int
    sim_seconds: float
    best_fitness: float
    best_max_d_deg: float
    trips: int
    failures: int


class Campaign:
    """One campaign in one run folder; build it with :meth:`start` or :meth:`resume`.

    Args:
        scenario: the resolved scenario (its ``[campaign]`` section says what runs).
        run_dir: the run folder.
        evaluator: the rollout backend; by default the scenario's (``campaign.backend``,
            ``campaign.workers``, ``campaign.address``), made by :meth:`run` and closed after it.
    """

    def __init__(self, scenario: Scenario, run_dir: Path, evaluator: Evaluator | None = None):
        self.scenario = scenario
        self.run_dir = Path(run_dir)
        c = scenario.campaign
        if c.episodes == 0 and c.sim_seconds == 0.0:
            raise CampaignError("campaign.episodes and campaign.sim_seconds are both 0: give the campaign a budget")
        self.agent: Agent = make_agent(c.agent, c.params, self._space(), c.seed)
        self.objective = OBJECTIVES[c.objective]
        self._evaluator = evaluator
        self.rows: list[dict[str, str]] = []
        self.generations: list[dict[str, str]] = []
        self.best: list[dict[str, Any]] = []
        self.next_index = 0
        self.episodes_used = 0
        self.sim_seconds_used = 0.0
        self.trips = 0
        self.failures = 0
        self.failure_traces = 0
        self.best_max_d = 0.0
        self.first_trip: dict[str, Any] | None = None
        self.traced_kinds: list[str] = []  # failure kinds already traced (failure_traces = "distinct")
        self.trace_record = -math.inf  # the best fitness saved as a record trace
        self.group_records: dict[str, float] = {}  # the same, per candidate group (Candidate.group)
        self.wall_s = 0.0  # wall time of the generations flown by this process and earlier ones
        self.trace_s = 0.0  # of which writing traces

    def _space(self) -> Parameterisation:
        from ast_toolkit.agents.base import AGENTS, load_all

        load_all()
        c = self.scenario.campaign
        name = c.policy or (AGENTS[c.agent].default_policy if c.agent in AGENTS else "mlp")
        return parameterisation(name, hidden=c.hidden, harmonics=c.harmonics, frame_s=self.scenario.fcc.frame_s)

    # -- run folder ---------------------------------------------------------------------------

    @classmethod
    def start(cls, scenario: Scenario, run_dir: str | Path, evaluator: Evaluator | None = None) -> Campaign:
        """A new campaign in ``run_dir`` (which must not hold a run already)."""
        run_dir = Path(run_dir)
        if (run_dir / "checkpoint.json").exists() or (run_dir / "run.json").exists():
            raise CampaignError(f"{run_dir}: holds a run already; continue it with --resume {run_dir}, "
                                "or choose another --out")
        camp = cls(scenario, run_dir, evaluator)
        run_dir.mkdir(parents=True, exist_ok=True)
        atomic_write_text(run_dir / "scenario.toml", scenario.to_toml())
        camp._write_run_json("running")
        return camp

    @classmethod
    def resume(cls, run_dir: str | Path, updates: dict[str, Any] | None = None,
               evaluator: Evaluator | None = None) -> Campaign:
        """The campaign of ``run_dir``, restored after its last completed generation.

        ``updates`` (dotted scenario keys, e.g. ``{"campaign.episodes": 800}``) may extend the
        budget or change the workers and the backend (a campaign started on one machine can go on
        on a Ray cluster); what would change the search itself is refused.
        """
        run_dir = Path(run_dir)
        if not (run_dir / "scenario.toml").is_file():
            raise CampaignError(f"{run_dir}: not a run folder (no scenario.toml)")
        try:
            scenario = load_scenario(run_dir / "scenario.toml")
        except ScenarioError as err:
            raise CampaignError(str(err)) from None
        for key in updates or {}:
            if key not in RESUMABLE_KEYS:
                raise CampaignError(f"--resume: {key} cannot change in a running campaign (only the budget, "
                                    "the workers and the backend can)")
        if updates:
            scenario = scenario.with_updates(updates)
        camp = cls(scenario, run_dir, evaluator)
        ckpt_path = run_dir / "checkpoint.json"
        if ckpt_path.is_file():
            try:
                ckpt = json.loads(ckpt_path.read_text())
                camp._load_checkpoint(ckpt)
            except (json.JSONDecodeError, KeyError, TypeError, ValueError) as err:
                raise CampaignError(f"{ckpt_path}: corrupt checkpoint ({err}); start the run again") from None
        truncate_candidates(run_dir, camp.agent.generation)  # the generations flown again
        if updates:
            atomic_write_text(run_dir / "scenario.toml", scenario.to_toml())
        camp._write_run_json("running")
        return camp

    def _load_checkpoint(self, ckpt: dict[str, Any]) -> None:
        self.agent.load_state_dict(ckpt["agent"])
        gen = int(ckpt["generation"])
        self.next_index = int(ckpt["next_index"])
        self.episodes_used = int(ckpt["episodes_used"])
        self.sim_seconds_used = float(ckpt["sim_seconds_used"])
        self.trips, self.failures = int(ckpt["trips"]), int(ckpt["failures"])
        self.failure_traces = int(ckpt["failure_traces"])
        self.traced_kinds = list(ckpt["traced_kinds"])
        self.trace_record = -math.inf if ckpt["trace_record"] is None else float(ckpt["trace_record"])
        self.group_records = {str(k): float(v) for k, v in ckpt.get("group_records", {}).items()}
        self.best_max_d = float(ckpt["best_max_d"])
        self.first_trip = ckpt["first_trip"]
        self.best = ckpt["best"]
        timing = self.run_dir / "timing.json"
        if timing.is_file():
            t = json.loads(timing.read_text())
            self.wall_s, self.trace_s = float(t["wall_s"]), float(t["trace_s"])
        # Rows written after the checkpoint (a generation cut short) are flown again.
        self.rows = [r for r in _read_csv(self.run_dir / "episodes.csv") if int(r["generation"]) < gen]
        self.generations = [r for r in _read_csv(self.run_dir / "generations.csv") if int(r["generation"]) < gen]
        if len(self.rows) != self.next_index:
            raise ValueError(f"episodes.csv has {len(self.rows)} rows before generation {gen}, "
                             f"the checkpoint expects {self.next_index}")

    def _write_run_json(self, status: str) -> None:
        c = self.scenario.campaign
        info = {
            "status": status,
            "agent": c.agent,
            "policy": self.agent.space.name,
            "policy_dim": self.agent.space.dim,
            "seed": c.seed,
            "objective": c.objective,
            "budget": {"episodes": c.episodes, "sim_seconds": c.sim_seconds},
            "scenario": self.scenario.name,
            "run_dir": str(self.run_dir),  # as given to `run`: the report's commands work from there
            "versions": {"ast_toolkit": ast_toolkit.__version__, "jsbsim": jsbsim.__version__},
            "generations": self.agent.generation,
            "episodes": self.episodes_used,
            "sim_seconds": self.sim_seconds_used,
            "trips": self.trips,
            "failures": self.failures,
            "best_fitness": self.agent.best_fitness if math.isfinite(self.agent.best_fitness) else None,
            "best_max_d_deg": self.best_max_d,
            "first_trip": self.first_trip,
            "timing": {"wall_s": self.wall_s, "trace_s": self.trace_s,
                       "trace_share": self.trace_s / self.wall_s if self.wall_s else 0.0},
        }
        atomic_write_text(self.run_dir / "run.json", json.dumps(info, indent=2) + "\n")

    # -- the loop -----------------------------------------------------------------------------

    @property
    def budget_left(self) -> bool:
        c = self.scenario.campaign
        if self.agent.done:
            return False
        if c.episodes and self.episodes_used >= c.episodes:
            return False
        return not (c.sim_seconds and self.sim_seconds_used >= c.sim_seconds)

    def run(self, on_generation: Callable[[Progress], None] | None = None) -> dict[str, Any]:
        """Fly generations until the budget is spent; return run.json's content."""
        c = self.scenario.campaign
        evaluator = self._evaluator or make_evaluator(self.scenario, c.workers, c.backend, c.address)
        try:
            while self.budget_left:
                self.step(evaluator)
                if on_generation is not None:
                    on_generation(self.progress())
        finally:
            if self._evaluator is None:
                evaluator.close()
        self._write_run_json("finished")
        return json.loads((self.run_dir / "run.json").read_text())

    def progress(self) -> Progress:
        return Progress(self.agent.generation, self.episodes_used, self.sim_seconds_used,
                        self.agent.best_fitness, self.best_max_d, self.trips, self.failures)

    def step(self, evaluator: Evaluator) -> None:
        """One generation: ask, fly, tell, write."""
        t0 = time.perf_counter()
        sc, c = self.scenario, self.scenario.campaign
        agent, space = self.agent, self.agent.space
        gen = agent.generation
        candidates = agent.ask()
        specs = [space.make(cand.theta, **cand.extra).spec() for cand in candidates]
        tasks = [
            Task(self.next_index + j, episode_seed(c.seed, self.next_index + j), spec, agent.wants_obs_stats,
                 agent.wants_transitions)
            for j, spec in enumerate(specs)
        ]
        outcomes = evaluator.map(tasks)
        fitness = []
        for o in outcomes:
            ok = o.episode is not None and o.episode.valid
            fitness.append(self.objective(o.episode, sc) if ok else None)
        valid_fit = [f for f in fitness if f is not None]
        worst = min(valid_fit) if valid_fit else 0.0
        # Once per episode: the attacker, the episodes table and the trace choice all use them.
        descs = [None if o.episode is None else descriptors(o.episode, sc) for o in outcomes]
        results = [
            Result(
                fitness=worst if f is None else f,
                valid=f is not None,
                failed=bool(o.episode is not None and o.episode.failures),
                obs_sum=o.obs_sum, obs_sq_sum=o.obs_sq_sum, obs_count=o.obs_count,
                descriptor=desc,
                observations=o.observations,
                actions=None if o.episode is None or o.observations is None else np.stack(
                    [o.episode["action_u"], o.episode["action_delay"]], axis=1),
                rewards=None if o.episode is None or o.observations is None else o.episode["d_deg"].copy(),
                terminated=bool(o.episode is not None and o.episode.end_reason != "time_limit"),
            )
            for o, f, desc in zip(outcomes, fitness, descs, strict=True)
        ]
        metrics = agent.tell(results)

        t_trace = time.perf_counter()
        groups = [cand.group for cand in candidates]
        traces = self._save_traces(gen, outcomes, fitness, specs, descs, groups)
        self.trace_s += time.perf_counter() - t_trace
        for o, f, desc in zip(outcomes, fitness, descs, strict=True):
            self.rows.append(self._row(gen, o, f, desc, traces.get(o.index)))
            self._account(o)
        self._update_best(candidates, specs, fitness, outcomes)
        self.next_index += len(tasks)
        self.generations.append({
            "generation": str(gen),
            "episodes": str(self.episodes_used),
            "sim_seconds": repr(self.sim_seconds_used),
            "best_fitness": repr(agent.best_fitness),
            "mean_fitness": repr(float(np.mean(valid_fit))) if valid_fit else "",
            "failures": str(self.failures),
            "trips": str(self.trips),
            "metrics": json.dumps(metrics, sort_keys=True),
        })
        append_candidates(self.run_dir, gen, ((t.index, t.seed, t.policy) for t in tasks))
        self.wall_s += time.perf_counter() - t0
        self._write_generation()

    def _account(self, o: Outcome) -> None:
        self.episodes_used += 1
        ep = o.episode
        if ep is None:
            return
        self.sim_seconds_used += ep.duration_s
        self.best_max_d = max(self.best_max_d, ep.max_d_deg)
        if ep.valid and ep.failures:
            self.failures += 1
        trip = ep.oracles["monitor_trip"]
        if trip is not None:
            self.trips += 1
            if self.first_trip is None:
                self.first_trip = {"episode": o.index, "episodes": self.episodes_used,
                                   "sim_seconds": self.sim_seconds_used, "time_s": trip.time_s}

    def _row(self, gen: int, o: Outcome, fit: float | None, desc: np.ndarray | None,
             trace: str | None) -> dict[str, str]:
        ep, sc = o.episode, self.scenario
        row: dict[str, Any] = {"episode": o.index, "generation": gen, "seed": o.seed, "fitness": fit,
                               "valid": bool(ep is not None and ep.valid), "error": o.error or "",
                               "trace": trace}
        if ep is not None:
            row.update({
                "return": ep.total_return, "max_d_deg": ep.max_d_deg,
                "sustained_d_deg": sustained_d(ep["d_deg"], sc.monitor.confirm_frames),
                "max_d_time_s": ep.max_d_time_s, "duration_s": ep.duration_s, "end_reason": ep.end_reason,
                "touchdown_sink_fps": ep.touchdown["sink_fps"] if ep.touchdown else None, "bounces": ep.bounces,
            })
            for name in ORACLES:
                row[f"{name}_s"] = ep.oracles[name].time_s if ep.oracles[name] else None
            row.update(zip(DESCRIPTORS, (float(x) for x in desc), strict=True))
            trip = ep.oracles["monitor_trip"]
            row.update(episode_fact_row(ep.__getitem__, None if trip is None else trip.time_s, sc))
        return {k: _fmt(row.get(k)) for k in COLUMNS}

    def _update_best(self, candidates, specs, fitness, outcomes, keep: int = 10) -> None:
        for cand, spec, f, o in zip(candidates, specs, fitness, outcomes, strict=True):
            if f is None:
                continue
            entry = {"episode": o.index, "seed": o.seed, "fitness": f, "theta": cand.theta.tolist(),
                     "policy": spec, "failures": o.episode.failures}
            if cand.group is not None:
                entry["group"] = cand.group
            self.best.append(entry)
        self.best.sort(key=lambda b: (-b["fitness"], b["episode"]))
        # The ten best, then the best of each candidate group not among them.
        kept, groups = self.best[:keep], {b.get("group") for b in self.best[:keep]}
        for b in self.best[keep:]:
            if b.get("group") is not None and b["group"] not in groups:
                kept.append(b)
                groups.add(b["group"])
        self.best = kept

    @staticmethod
    def _failure_key(episode: Episode, desc: np.ndarray) -> str:
        return "+".join(episode.failures) + "@" + ",".join(map(str, coverage_cell(desc)))

    def _save_traces(self, gen, outcomes, fitness, specs, descs, groups) -> dict[int, str]:
        """Trace files of this generation's failures and best episodes: {episode index: relative path}.

        Candidates with a group (``Candidate.group``) also have each group's best of the generation
        traced, by the same rule against that group's own record.
        """
        c = self.scenario.campaign
        chosen: dict[int, int] = {}
        for j, o in enumerate(outcomes):
            ep = o.episode
            if ep is None or not ep.failures or self.failure_traces >= c.max_failure_traces:
                continue
            if c.failure_traces == "distinct":
                key = self._failure_key(ep, descs[j])
                if key in self.traced_kinds:
                    continue
                self.traced_kinds.append(key)
            chosen[j] = o.index
            self.failure_traces += 1
        order = sorted((j for j, f in enumerate(fitness) if f is not None), key=lambda j: (-fitness[j], j))
        for j in order[: c.traces_per_generation]:
            if c.trace_records_only and fitness[j] <= self.trace_record:
                break
            self.trace_record = max(self.trace_record, fitness[j])
            chosen.setdefault(j, outcomes[j].index)
        group_best: dict[str, int] = {}
        for j in order if c.traces_per_generation else ():
            if groups[j] is not None:
                group_best.setdefault(groups[j], j)
        for g, j in group_best.items():
            if c.trace_records_only and fitness[j] <= self.group_records.get(g, -math.inf):
                continue
            self.group_records[g] = max(self.group_records.get(g, -math.inf), fitness[j])
            chosen.setdefault(j, outcomes[j].index)
        out = {}
        for j, index in sorted(chosen.items()):
            rel = f"traces/episode-{index:07d}.mcap"
            write_trace(self.run_dir / rel, outcomes[j].episode, self.scenario, specs[j], seed=outcomes[j].seed,
                        attacker=c.agent, extra_metadata=None if groups[j] is None else {"group": groups[j]})
            out[index] = rel
        return out

    def _write_generation(self) -> None:
        d = self.run_dir
        atomic_write_text(d / "episodes.csv", _csv(COLUMNS, self.rows))
        atomic_write_text(d / "generations.csv", _csv(GENERATION_COLUMNS, self.generations))
        atomic_write_text(d / "best.json", json.dumps(self.best, indent=1) + "\n")
        ckpt = {
            "generation": self.agent.generation,
            "next_index": self.next_index,
            "episodes_used": self.episodes_used,
            "sim_seconds_used": self.sim_seconds_used,
            "trips": self.trips,
            "failures": self.failures,
            "failure_traces": self.failure_traces,
            "traced_kinds": self.traced_kinds,
            "trace_record": self.trace_record if math.isfinite(self.trace_record) else None,
            "best_max_d": self.best_max_d,
            "first_trip": self.first_trip,
            "best": self.best,
            "agent": self.agent.state_dict(),
        }
        if self.group_records:  # only attackers that group their candidates have them
            ckpt["group_records"] = self.group_records
        atomic_write_text(d / "checkpoint.json", json.dumps(ckpt) + "\n")
        # Wall-clock figures differ from run to run: kept apart from the results.
        atomic_write_text(d / "timing.json", json.dumps({"wall_s": self.wall_s, "trace_s": self.trace_s}) + "\n")
        self._write_run_json("running")


def covered_cells(rows: list[dict[str, str]]) -> set[tuple[int, ...]]:
    """Coverage-grid cells visited by the valid episodes of an episodes table."""
    cells = set()
    for r in rows:
        if r["valid"] == "1":
            cells.add(coverage_cell(np.array([float(r[k]) for k in DESCRIPTORS])))
    return cells


def failing_cells(rows: list[dict[str, str]]) -> set[tuple[int, ...]]:
    """Coverage-grid cells of the valid episodes in which any failure oracle fired."""
    return covered_cells([r for r in rows if any(r.get(f"{k}_s", "") != "" for k in ORACLES)])
