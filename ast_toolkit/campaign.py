"""Campaigns: an attacker, an evaluator and a run folder, generation after generation.

A generation is: ``agent.ask()`` -> one policy per candidate -> rollouts (the evaluator) ->
fitness -> ``agent.tell()`` -> the run folder updated. Candidate number i of the campaign (counted
from 0 over all generations) flies episode seed ``episode_seed(campaign seed, i)``, so the results
do not depend on the number of workers or the order they finish in.

The run folder (every file written atomically, so an interruption at any moment leaves it
consistent; ``--resume`` continues from the last completed generation and ends with the same
files as an uninterrupted run)::

    scenario.toml      the resolved scenario, command-line overrides included
    settings.json      the settings resume must not change (the scenario less RESUMABLE_KEYS), with
                       their SHA-256; ``--resume`` refuses a scenario.toml that differs from them
    run.json           what ran (attacker, parameterisation, seed, versions) and its status
    episodes.csv       one row per episode (COLUMNS below)
    generations.csv    one row per generation: budget used, best and mean fitness, trips, metrics
    best.json          the best candidates so far (parameters, policy spec, fitness), and each
                       candidate group's best (LEADS: one per skill)
    checkpoint.json    the attacker's state and the campaign's counters after the last generation
                       (written at the start too), without the attacker's append-only history
    history.jsonl      that history (CMA-ES's and pyribs' asked solutions and their fitness, NS-ES's
                       novelty archive): one line per generation, appended and fsynced; the
                       checkpoint says how many lines it covers, resume cuts the file back to them
    timing.json        wall-clock seconds of the generations, and of the trace writing among them
    traces/            saved episodes: MCAP traces of failures and of each generation's best (and
                       of each candidate group's best, the group in the trace's metadata), at most
                       ``campaign.max_failure_traces`` and ``campaign.max_record_traces`` of them

Invalid episodes (the ``sim_fault`` oracle fired, or the rollout raised, or its worker died) are
never findings: they count in the budget and have a row (``valid`` 0, ``invalid_reason``,
``invalid_frame``), but no trip, failure, trace or best entry, and the attacker gets them as
``Result(valid=False)`` with no descriptor and no transitions (each attacker's docstring says
how it ranks them). A campaign in which more than half of the episodes are invalid in
``INVALID_STREAK`` generations in a row stops (:class:`CampaignStopped`).
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jsbsim
import numpy as np

import ast_toolkit
from ast_toolkit.agents.base import Agent, Result, make_agent
from ast_toolkit.behaviour import DESCRIPTORS, coverage_cell, descriptors
from ast_toolkit.candidates import append_candidates, truncate_candidates
from ast_toolkit.contract import ORACLES, Episode
from ast_toolkit.evaluate import Evaluator, Outcome, Task, make_evaluator
from ast_toolkit.fileio import atomic_write_text
from ast_toolkit.mechanism_facts import FACT_COLUMNS, episode_fact_row
from ast_toolkit.policies.params import Parameterisation, parameterisation
from ast_toolkit.scenario import Scenario, ScenarioError, load_scenario
from ast_toolkit.traces import write_trace


class CampaignError(ValueError):
    """A user error about a campaign or its run folder (exit code 2 at the command line)."""


class CampaignStopped(RuntimeError):
    """The campaign stopped before its budget: most of its episodes are invalid (exit code 3)."""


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
    + ("trace", "invalid_reason", "invalid_frame")
    + FACT_COLUMNS  # the facts the mechanism rules read at a trip (ast_toolkit.mechanism_facts)
)
GENERATION_COLUMNS = ("generation", "episodes", "sim_seconds", "best_fitness", "mean_fitness", "failures",
                      "trips", "metrics")


#: The scenario keys ``--resume`` may change: the budget and where the rollouts fly, never the search.
RESUMABLE_KEYS = ("campaign.episodes", "campaign.sim_seconds", "campaign.workers", "campaign.backend",
                  "campaign.address")


#: Generations in a row with more than half of their episodes invalid that stop a campaign.
INVALID_STREAK = 3

SETTINGS_FILE = "settings.json"
HISTORY_FILE = "history.jsonl"


def _flatten(data: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in data.items():
        if isinstance(value, dict) and value:
            out.update(_flatten(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def campaign_settings(scenario: Scenario) -> dict[str, Any]:
    """The scenario as dotted keys, less :data:`RESUMABLE_KEYS`: what a resumed run must share."""
    return {k: v for k, v in _flatten(scenario.to_dict()).items() if k not in RESUMABLE_KEYS}


def settings_hash(settings: dict[str, Any]) -> str:
    """SHA-256 (hex) of :func:`campaign_settings` as canonical JSON."""
    text = json.dumps(settings, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def invalid_reason(outcome: Outcome) -> str | None:
    """Why ``outcome`` is invalid (the sim_fault's ``reason``, or ``rollout_error``), None when valid."""
    ep = outcome.episode
    if ep is None:
        return "rollout_error"
    fault = ep.oracles["sim_fault"]
    if fault is None:
        return None
    return str(fault.evidence.get("reason") or "sim_fault")


def invalid_frame(outcome: Outcome) -> int | None:
    """The frame of the sim_fault of ``outcome`` (from its evidence), None when unknown or valid."""
    ep = outcome.episode
    fault = None if ep is None else ep.oracles["sim_fault"]
    frame = None if fault is None else fault.evidence.get("frame")
    return None if frame is None else int(frame)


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
        self.record_traces = 0  # record traces saved (campaign.max_record_traces)
        self.invalid_streak = 0  # generations in a row with more than half of their episodes invalid
        self.streak_reasons: dict[str, int] = {}  # their invalid episodes by reason
        self.history_lines = 0  # lines of history.jsonl the checkpoint covers
        self._history_len: dict[str, int] = {}  # entries of each append-only state list written so far
        self.settings = campaign_settings(scenario)
        self.stop_reason: str | None = None

    def _space(self) -> Parameterisation:
        from ast_toolkit.agents import AGENTS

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
        settings = {"sha256": settings_hash(camp.settings), "settings": camp.settings}
        atomic_write_text(run_dir / SETTINGS_FILE, json.dumps(settings, indent=1, sort_keys=True) + "\n")
        (run_dir / HISTORY_FILE).unlink(missing_ok=True)
        camp._write_checkpoint()  # from now on a missing checkpoint means a damaged folder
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
        cls._check_settings(run_dir, scenario)
        if updates:
            scenario = scenario.with_updates(updates)
        camp = cls(scenario, run_dir, evaluator)
        for leftover in [*run_dir.glob(".*.tmp"), *(run_dir / "traces").glob(".*.tmp")]:
            leftover.unlink(missing_ok=True)  # half-written files of an interrupted atomic write
        ckpt_path = run_dir / "checkpoint.json"
        if ckpt_path.is_file():
            try:
                ckpt = json.loads(ckpt_path.read_text())
            except (json.JSONDecodeError, UnicodeDecodeError) as err:
                raise CampaignError(f"{ckpt_path}: corrupt checkpoint ({err}); start the run again") from None
            if not isinstance(ckpt, dict):
                raise CampaignError(f"{ckpt_path}: corrupt checkpoint (not a JSON object); start the run again")
            agent = ckpt.get("agent", {}).get("name") if isinstance(ckpt.get("agent"), dict) else None
            if agent != scenario.campaign.agent:
                raise CampaignError(f"{ckpt_path}: the checkpoint is of attacker {agent!r}, the run's scenario.toml "
                                    f"says campaign.agent = {scenario.campaign.agent!r}; the folder is damaged")
            try:
                camp._load_checkpoint(ckpt)
            except CampaignError:
                raise
            except (KeyError, TypeError, ValueError) as err:
                raise CampaignError(f"{ckpt_path}: corrupt checkpoint ({err}); start the run again") from None
        else:
            gens = run_dir / "generations.csv"
            done = len(_read_csv(gens)) if gens.is_file() else 0
            if done:
                raise CampaignError(f"{ckpt_path}: missing, but generations.csv holds {done} completed generations; "
                                    "the folder is damaged and cannot resume (start the run again in another --out)")
            # Stopped before its first checkpoint: nothing to keep, it starts again from the beginning.
            for name in ("episodes.csv", "generations.csv", "best.json", HISTORY_FILE):
                (run_dir / name).unlink(missing_ok=True)
            camp._write_checkpoint()
        truncate_candidates(run_dir, camp.agent.generation)  # the generations flown again
        if updates:
            atomic_write_text(run_dir / "scenario.toml", scenario.to_toml())
        camp._write_run_json("running")
        return camp

    @staticmethod
    def _check_settings(run_dir: Path, scenario: Scenario) -> None:
        """Refuse a scenario.toml that is not the one the run started with (RESUMABLE_KEYS aside)."""
        path = run_dir / SETTINGS_FILE
        try:
            stored = json.loads(path.read_text())
            sha, before = stored["sha256"], stored["settings"]
            if not isinstance(before, dict) or settings_hash(before) != sha:
                raise ValueError("its settings do not match their sha256")
        except FileNotFoundError:
            raise CampaignError(f"{path}: missing; without it the run's settings cannot be checked, so it "
                                "cannot resume (start the run again in another --out)") from None
        except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError, ValueError) as err:
            raise CampaignError(f"{path}: damaged ({err}); the run cannot resume") from None
        now = campaign_settings(scenario)
        if settings_hash(now) != sha:
            differ = sorted(k for k in before.keys() | now.keys() if before.get(k, None) != now.get(k, None)
                            or (k in before) != (k in now))
            shown = ", ".join(f"{k} ({before.get(k, 'unset')!r} -> {now.get(k, 'unset')!r})" for k in differ[:5])
            more = f" and {len(differ) - 5} more" if len(differ) > 5 else ""
            raise CampaignError(f"{run_dir / 'scenario.toml'}: differs from the settings the run started with: "
                                f"{shown}{more}; only {', '.join(RESUMABLE_KEYS)} may change on --resume")

    def _load_checkpoint(self, ckpt: dict[str, Any]) -> None:
        gen = int(ckpt["generation"])
        self.history_lines = int(ckpt.get("history_lines", 0))
        state = ckpt["agent"]
        history = self._read_history(self.history_lines)
        missing = [k for k in self.agent.append_only if k not in state["agent"]]
        if missing:  # kept in history.jsonl (a checkpoint of an older version holds them itself)
            state = {**state, "agent": dict(state["agent"])}
            for key in missing:
                state["agent"][key] = [item for line in history for item in line[key]]
        self._history_len = {k: len(state["agent"].get(k, [])) for k in self.agent.append_only}
        self.agent.load_state_dict(state)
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
        self.record_traces = int(ckpt.get("record_traces", 0))
        self.invalid_streak = int(ckpt.get("invalid_streak", 0))
        self.streak_reasons = {str(k): int(v) for k, v in ckpt.get("streak_reasons", {}).items()}
        timing = self.run_dir / "timing.json"
        if timing.is_file():
            t = json.loads(timing.read_text())
            self.wall_s, self.trace_s = float(t["wall_s"]), float(t["trace_s"])
        # Rows written after the checkpoint (a generation cut short) are flown again.
        if gen == 0:  # nothing completed yet: the tables may not be there
            return
        for name in ("episodes.csv", "generations.csv"):
            if not (self.run_dir / name).is_file():
                raise CampaignError(f"{self.run_dir / name}: missing, but the checkpoint covers {gen} generations; "
                                    "the folder is damaged and cannot resume")
        self.rows = [r for r in _read_csv(self.run_dir / "episodes.csv") if int(r["generation"]) < gen]
        self.generations = [r for r in _read_csv(self.run_dir / "generations.csv") if int(r["generation"]) < gen]
        if len(self.rows) != self.next_index:
            raise ValueError(f"episodes.csv has {len(self.rows)} rows before generation {gen}, "
                             f"the checkpoint expects {self.next_index}")

    def _read_history(self, lines: int) -> list[dict[str, Any]]:
        """The first ``lines`` lines of history.jsonl; the file is cut back to them (a generation
        cut short after its line was appended)."""
        path = self.run_dir / HISTORY_FILE
        if lines == 0:
            path.unlink(missing_ok=True)
            return []
        if not path.is_file():
            raise CampaignError(f"{path}: missing, but the checkpoint covers {lines} lines of it; the folder "
                                "is damaged and cannot resume")
        out, size = [], 0
        with path.open("rb") as f:
            for raw in f:
                if len(out) == lines:
                    break
                if not raw.endswith(b"\n"):
                    break
                out.append(json.loads(raw))
                size += len(raw)
        if len(out) < lines:
            raise CampaignError(f"{path}: {len(out)} complete lines, the checkpoint covers {lines}; the folder "
                                "is damaged and cannot resume")
        if path.stat().st_size != size:
            with path.open("r+b") as f:
                f.truncate(size)
                os.fsync(f.fileno())
        return out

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
            "settings_sha256": settings_hash(self.settings),
            "timing": {"wall_s": self.wall_s, "trace_s": self.trace_s,
                       "trace_share": self.trace_s / self.wall_s if self.wall_s else 0.0},
        }
        if self.stop_reason is not None:
            info["stop_reason"] = self.stop_reason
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

    def run(self, on_generation: Callable[[Progress], None] | None = None,
            on_episode: Callable[[Outcome], None] | None = None,
            on_warning: Callable[[str], None] | None = None) -> dict[str, Any]:
        """Fly generations until the budget is spent; return run.json's content.

        Args:
            on_generation: called after each generation with the campaign's progress.
            on_episode: called with each episode's outcome as it comes in (the evaluator's map).
            on_warning: called with a one-line message for each episode recorded invalid because
                its rollout raised or its worker process died (after its last attempt).

        Raises:
            CampaignStopped: more than half of the episodes invalid in ``INVALID_STREAK``
                generations in a row (run.json's status says ``stopped``, with the reason).
        """
        c = self.scenario.campaign
        evaluator = self._evaluator or make_evaluator(self.scenario, c.workers, c.backend, c.address)
        try:
            while True:
                self._check_invalid_streak()
                if not self.budget_left:
                    break
                self.step(evaluator, on_episode, on_warning)
                if on_generation is not None:
                    on_generation(self.progress())
        finally:
            if self._evaluator is None:
                evaluator.close()
        self._write_run_json("finished")
        return json.loads((self.run_dir / "run.json").read_text())

    def _check_invalid_streak(self) -> None:
        if self.invalid_streak < INVALID_STREAK:
            return
        reason, count = max(self.streak_reasons.items(), key=lambda kv: (kv[1], kv[0]))
        total = sum(self.streak_reasons.values())
        first = self.agent.generation - self.invalid_streak
        self.stop_reason = (f"more than half of the episodes were invalid in {self.invalid_streak} generations in a "
                            f"row (generations {first} to {self.agent.generation - 1}); commonest reason: {reason} "
                            f"({count} of {total} invalid episodes)")
        self._write_run_json("stopped")
        raise CampaignStopped(f"campaign stopped: {self.stop_reason}")

    def progress(self) -> Progress:
        return Progress(self.agent.generation, self.episodes_used, self.sim_seconds_used,
                        self.agent.best_fitness, self.best_max_d, self.trips, self.failures)

    def step(self, evaluator: Evaluator, on_episode: Callable[[Outcome], None] | None = None,
             on_warning: Callable[[str], None] | None = None) -> None:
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
        outcomes = evaluator.map(tasks, on_episode) if on_episode is not None else evaluator.map(tasks)
        fitness = []
        for o in outcomes:
            ok = o.episode is not None and o.episode.valid
            fitness.append(self.objective(o.episode, sc) if ok else None)
        valid_fit = [f for f in fitness if f is not None]
        worst = min(valid_fit) if valid_fit else 0.0
        # Once per episode: the attacker, the episodes table and the trace choice all use them.
        descs = [None if f is None else descriptors(o.episode, sc) for o, f in zip(outcomes, fitness, strict=True)]
        # An invalid episode tells the attacker only that it is invalid, with the generation's worst
        # valid fitness as its penalty: no descriptor, no observations, no transitions.
        results = [
            Result(
                fitness=worst if f is None else f,
                valid=f is not None,
                failed=bool(f is not None and o.episode.failures),
                obs_sum=None if f is None else o.obs_sum, obs_sq_sum=None if f is None else o.obs_sq_sum,
                obs_count=0 if f is None else o.obs_count,
                descriptor=None if f is None else desc,
                observations=None if f is None else o.observations,
                actions=None if f is None or o.observations is None else np.stack(
                    [o.episode["action_u"], o.episode["action_delay"]], axis=1),
                rewards=None if f is None or o.observations is None else o.episode["d_deg"].copy(),
                terminated=bool(f is not None and o.episode.end_reason != "time_limit"),
            )
            for o, f, desc in zip(outcomes, fitness, descs, strict=True)
        ]
        metrics = agent.tell(results)
        for o in outcomes:
            if o.error is not None and on_warning is not None:
                on_warning(f"episode {o.index}: {o.error}, {o.attempts} attempt{'s' if o.attempts != 1 else ''}; "
                           "recorded invalid")
        reasons = [r for r in (invalid_reason(o) for o in outcomes) if r is not None]
        if 2 * len(reasons) > len(outcomes):
            self.invalid_streak += 1
            for r in reasons:
                self.streak_reasons[r] = self.streak_reasons.get(r, 0) + 1
        else:
            self.invalid_streak, self.streak_reasons = 0, {}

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
        if not ep.valid:  # spent budget, never a finding
            return
        self.best_max_d = max(self.best_max_d, ep.max_d_deg)
        if ep.failures:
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
                               "trace": trace, "invalid_reason": invalid_reason(o), "invalid_frame": invalid_frame(o)}
        if ep is not None:
            row.update({
                "return": ep.total_return, "max_d_deg": ep.max_d_deg,
                "sustained_d_deg": sustained_d(ep["d_deg"], sc.monitor.confirm_frames),
                "max_d_time_s": ep.max_d_time_s, "duration_s": ep.duration_s, "end_reason": ep.end_reason,
                "touchdown_sink_fps": ep.touchdown["sink_fps"] if ep.touchdown else None, "bounces": ep.bounces,
            })
            for name in ORACLES:
                row[f"{name}_s"] = ep.oracles[name].time_s if ep.oracles[name] else None
            if desc is not None:  # an invalid episode has no behaviour descriptors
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
            if fitness[j] is None or not ep.failures or self.failure_traces >= c.max_failure_traces:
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
            if j not in chosen and self.record_traces < c.max_record_traces:
                chosen[j] = outcomes[j].index
                self.record_traces += 1
        group_best: dict[str, int] = {}
        for j in order if c.traces_per_generation else ():
            if groups[j] is not None:
                group_best.setdefault(groups[j], j)
        for g, j in group_best.items():
            if c.trace_records_only and fitness[j] <= self.group_records.get(g, -math.inf):
                continue
            self.group_records[g] = max(self.group_records.get(g, -math.inf), fitness[j])
            if j not in chosen and self.record_traces < c.max_record_traces:
                chosen[j] = outcomes[j].index
                self.record_traces += 1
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
        self._write_checkpoint()
        # Wall-clock figures differ from run to run: kept apart from the results.
        atomic_write_text(d / "timing.json", json.dumps({"wall_s": self.wall_s, "trace_s": self.trace_s}) + "\n")
        self._write_run_json("running")

    def _write_checkpoint(self) -> None:
        """checkpoint.json, after appending the attacker's new history entries to history.jsonl."""
        d = self.run_dir
        state = self.agent.state_dict()
        if self.agent.append_only:
            inner = dict(state["agent"])
            line = {}
            for key in self.agent.append_only:
                items = inner.pop(key)
                line[key] = items[self._history_len.get(key, 0):]
                self._history_len[key] = len(items)
            state = {**state, "agent": inner}
            if self.agent.generation > 0:  # at the start there is no history yet
                with (d / HISTORY_FILE).open("ab") as f:
                    f.write(json.dumps(line, separators=(",", ":")).encode("utf-8") + b"\n")
                    f.flush()
                    os.fsync(f.fileno())
                self.history_lines += 1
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
            "record_traces": self.record_traces,
            "invalid_streak": self.invalid_streak,
            "streak_reasons": self.streak_reasons,
            "history_lines": self.history_lines,
            "agent": state,
        }
        if self.group_records:  # only attackers that group their candidates have them
            ckpt["group_records"] = self.group_records
        atomic_write_text(d / "checkpoint.json", json.dumps(ckpt) + "\n")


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
