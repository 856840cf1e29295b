"""Campaigns: an attacker, an evaluator and a run folder, generation after generation.

A generation is: ``agent.ask()`` -> one policy per candidate -> rollouts (the evaluator) ->
fitness -> ``agent.tell()`` -> the run folder updated. Candidate number i of the campaign (counted
from 0 over all generations) flies episode seed ``episode_seed(campaign seed, i)`` (the seed streams
are :mod:`ast_toolkit.seeds`, part of the reproducibility contract), unless the
candidate carries its own seed (``Candidate.seed``: Go-Explore's returns fly the seed of the episode
they return into), so the results do not depend on the number of workers or the order they finish in.

The run folder is :mod:`ast_toolkit.runfolder`'s (its files, schemas and version); every file is
written atomically, so an interruption at any moment leaves it consistent, and ``--resume``
(:mod:`ast_toolkit.campaign.resume`) continues from the last completed generation and ends with the same
files as an uninterrupted run. Traces are saved of failures and of each generation's best (and of
each candidate group's best, the group in the trace's metadata), chosen by
:mod:`ast_toolkit.campaign.trace_choice`; the fitness is one of :mod:`ast_toolkit.measures.objectives`. The scenario's
``[[requirements]]`` (:mod:`ast_toolkit.requirements`) are evaluated in the campaign's process
(:mod:`ast_toolkit.campaign.judge`), on every valid episode: their robustness, time and deciding sub-formula are columns of the row, a
falsified one is an event of the episode (so a failure for the counters, the trace choice and the
trace), and with ``campaign.objective = "robustness"`` the same verdicts give the fitness.

Invalid episodes (the ``sim_fault`` oracle fired, or the rollout raised, or its worker died) are
never findings: they count in the budget and have a row (``valid`` 0, ``invalid_reason``,
``invalid_frame``), but no trip, failure, trace or best entry, and the attacker gets them as
``Result(valid=False)`` with no descriptor and no transitions (each attacker's docstring says
how it ranks them). A campaign in which more than half of the episodes are invalid in
``INVALID_STREAK`` generations in a row stops (:class:`CampaignStopped`).
"""

from __future__ import annotations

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
from ast_toolkit import runfolder as rf
from ast_toolkit.agents.base import Agent, make_agent
from ast_toolkit.agents.torch_codec import OlderCheckpointError
from ast_toolkit.campaign.judge import judge
from ast_toolkit.campaign.resume import campaign_settings, resumed_scenario
from ast_toolkit.campaign.rows import episode_row, invalid_reason
from ast_toolkit.campaign.state import CampaignState
from ast_toolkit.campaign.trace_choice import TraceChoice
from ast_toolkit.evaluation.base import Evaluator, Outcome, Task
from ast_toolkit.evaluation.local import make_evaluator
from ast_toolkit.lanes import lane_laws
from ast_toolkit.measures.objectives import OBJECTIVES
from ast_toolkit.policies.params import Parameterisation, parameterisation
from ast_toolkit.requirements import Requirements, requirement_columns
from ast_toolkit.runfolder import EPISODE_COLUMNS, RunFolderError, settings_hash
from ast_toolkit.scenario import Scenario
from ast_toolkit.seeds import episode_seed
from ast_toolkit.traces import write_trace


class CampaignError(ValueError):
    """A user error about a campaign or its run folder (exit code 2 at the command line)."""


class CampaignStopped(RuntimeError):
    """The campaign stopped before its budget: most of its episodes are invalid (exit code 3)."""


#: Generations in a row with more than half of their episodes invalid that stop a campaign.
INVALID_STREAK = 3


def _rows_before(path: Path, required: tuple[str, ...], generation: int) -> list[dict[str, str]]:
    """The rows of a run table before ``generation``, their integer columns checked (RunFolderError
    naming the file, line and column otherwise)."""
    rows, _ = rf.read_table(path, required)
    integers = [c for c in ("episode", "generation", "seed", "valid", "episodes") if c in required]
    rf.check_cells(path, rows, integers)
    return [r for r in rows if int(r["generation"]) < generation]


def _failed_unflown(run_dir: Path) -> bool:
    """Whether ``run_dir`` holds a run that failed (run.json's status) before it flew an episode."""
    try:
        info = json.loads((run_dir / rf.RUN_FILE).read_text())
        ckpt = rf.read_checkpoint(run_dir)
    except (OSError, ValueError):
        return False
    return (isinstance(info, dict) and info.get("status") == "failed" and ckpt is not None
            and ckpt.get("next_index") == 0)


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
        self.agent: Agent = make_agent(c.agent, c.params, self._space(), c.seed)
        self.objective = OBJECTIVES[c.objective]
        self.requirements = Requirements(scenario.requirement_specs())
        self.episode_columns = EPISODE_COLUMNS + requirement_columns(self.requirements.names)
        self._evaluator = evaluator
        self.rows: list[rf.EpisodeRow] = []
        self.generations: list[dict[str, str]] = []
        self.state = CampaignState()
        self.traces = TraceChoice(c)
        self.wall_s = 0.0  # wall time of the generations flown by this process and earlier ones
        self.trace_s = 0.0  # of which writing traces
        self._history_len: dict[str, int] = {}  # entries of each append-only state list written so far
        self.settings = campaign_settings(scenario)
        self.stop_reason: str | None = None
        self._lock: rf.FolderLock | None = None  # held from start or resume to the end of run()

    def _space(self) -> Parameterisation:
        from ast_toolkit.agents import AGENTS

        c = self.scenario.campaign
        name = c.policy or (AGENTS[c.agent].default_policy if c.agent in AGENTS else "mlp")
        return parameterisation(name, hidden=c.hidden, harmonics=c.harmonics, frame_s=self.scenario.fcc.frame_s,
                                parity=c.parity_input)

    # -- run folder ---------------------------------------------------------------------------

    @classmethod
    def start(cls, scenario: Scenario, run_dir: str | Path, evaluator: Evaluator | None = None) -> Campaign:
        """A new campaign in ``run_dir``, which must not hold a run already, unless that run failed
        (run.json's status) before its first generation: then its files are deleted first."""
        run_dir = Path(run_dir)
        camp = cls(scenario, run_dir, evaluator)
        if rf.holds_run(run_dir) and not _failed_unflown(run_dir):
            raise CampaignError(f"{run_dir}: holds a run already; continue it with --resume {run_dir}, "
                                "or choose another --out")
        run_dir.mkdir(parents=True, exist_ok=True)
        camp._hold()
        try:
            if rf.holds_run(run_dir):  # it failed before its first generation: nothing in it to keep
                rf.remove_run(run_dir)
            rf.write_scenario(run_dir, scenario.to_toml())
            rf.write_settings(run_dir, camp.settings)
            rf.remove_history(run_dir)
            camp._write_checkpoint()  # from now on a missing checkpoint means a damaged folder
            camp._write_run_json("running")
        except BaseException:
            camp.release()
            raise
        return camp

    @classmethod
    def resume(cls, run_dir: str | Path, updates: dict[str, Any] | None = None,
               evaluator: Evaluator | None = None) -> Campaign:
        """The campaign of ``run_dir``, restored after its last completed generation.

        ``updates`` (dotted scenario keys, e.g. ``{"campaign.episodes": 800}``) may extend the
        budget or change the workers and the backend (a campaign started on one machine can go on
        on a Ray cluster); what would change the search itself is refused
        (:mod:`ast_toolkit.campaign.resume`), and so is a run folder of a newer version.
        """
        run_dir = Path(run_dir)
        try:
            rf.check_no_links(run_dir)
            return cls._resume(run_dir, updates, evaluator)
        except RunFolderError as err:
            raise CampaignError(str(err)) from None

    @classmethod
    def _resume(cls, run_dir: Path, updates: dict[str, Any] | None, evaluator: Evaluator | None) -> Campaign:
        scenario = resumed_scenario(run_dir, updates)
        camp = cls(scenario, run_dir, evaluator)
        camp._hold()
        try:
            camp._restore(updates)
        except BaseException:
            camp.release()
            raise
        return camp

    def _hold(self) -> None:
        try:
            self._lock = rf.FolderLock(self.run_dir)
        except RunFolderError as err:
            raise CampaignError(str(err)) from None

    def release(self) -> None:
        """Release the run folder's lock (:meth:`run` does at its end; a caller flying generations
        itself with :meth:`step` does when it stops, or :meth:`finish` does)."""
        if self._lock is not None:
            self._lock.release()
            self._lock = None

    def _restore(self, updates: dict[str, Any] | None) -> None:
        """Restore the campaign after its last completed generation, under its lock."""
        run_dir, scenario = self.run_dir, self.scenario
        rf.remove_leftovers(run_dir)  # half-written files of an interrupted atomic write
        ckpt_path = run_dir / rf.CHECKPOINT_FILE
        ckpt = rf.read_checkpoint(run_dir)
        if ckpt is not None:
            agent = ckpt.get("agent", {}).get("name") if isinstance(ckpt.get("agent"), dict) else None
            if agent != scenario.campaign.agent:
                raise CampaignError(f"{ckpt_path}: the checkpoint is of attacker {agent!r}, the run's scenario.toml "
                                    f"says campaign.agent = {scenario.campaign.agent!r}; the folder is damaged")
            try:
                self._load_checkpoint(ckpt)
            except (CampaignError, RunFolderError):
                raise
            except OlderCheckpointError as err:  # a format this version no longer reads: say so plainly
                raise CampaignError(f"{ckpt_path}: {err}") from None
            except (KeyError, TypeError, ValueError) as err:
                raise CampaignError(f"{ckpt_path}: corrupt checkpoint ({err}); start the run again") from None
        else:
            gens = run_dir / rf.GENERATIONS_FILE
            done = len(rf.read_csv(gens)) if gens.is_file() else 0
            if done:
                raise CampaignError(f"{ckpt_path}: missing, but generations.csv holds {done} completed generations; "
                                    "the folder is damaged and cannot resume (start the run again in another --out)")
            # Stopped before its first checkpoint: nothing to keep, it starts again from the beginning.
            rf.remove_results(run_dir)
            self._write_checkpoint()
        rf.truncate_candidates(run_dir, self.agent.generation)  # the generations flown again
        if updates:
            rf.write_scenario(run_dir, scenario.to_toml())
        self._write_run_json("running")

    def _load_checkpoint(self, ckpt: dict[str, Any]) -> None:
        gen = int(ckpt["generation"])
        self.state = CampaignState.from_checkpoint(ckpt)
        state = ckpt["agent"]
        self.agent.check_state(state)  # a checkpoint of another setting of the attacker: say which, before reading
        history = rf.read_history(self.run_dir, self.state.history_lines)
        missing = [k for k in self.agent.append_only if k not in state["agent"]]
        if missing:  # kept in history.jsonl (a checkpoint of an older version holds them itself)
            state = {**state, "agent": dict(state["agent"])}
            for key in missing:
                state["agent"][key] = [item for line in history for item in line[key]]
        self._history_len = {k: len(state["agent"].get(k, [])) for k in self.agent.append_only}
        self.agent.load_state_dict(state)
        self.traces.load(ckpt)
        timing = rf.read_timing(self.run_dir)
        if timing is not None:
            self.wall_s, self.trace_s = timing
        # Rows written after the checkpoint (a generation cut short) are flown again.
        if gen == 0:  # nothing completed yet: the tables may not be there
            return
        for name in (rf.EPISODES_FILE, rf.GENERATIONS_FILE):
            if not (self.run_dir / name).is_file():
                raise CampaignError(f"{self.run_dir / name}: missing, but the checkpoint covers {gen} generations; "
                                    "the folder is damaged and cannot resume")
        self.rows = [rf.EpisodeRow(r) for r in _rows_before(self.run_dir / rf.EPISODES_FILE, rf.EPISODE_REQUIRED, gen)]
        self.generations = _rows_before(self.run_dir / rf.GENERATIONS_FILE, rf.GENERATION_REQUIRED, gen)
        if len(self.rows) != self.state.next_index:
            raise RunFolderError(f"{self.run_dir / rf.EPISODES_FILE}: {len(self.rows)} rows before generation {gen}, "
                                 f"the checkpoint covers {self.state.next_index} episodes; the folder is damaged and "
                                 "cannot resume")
        rf.check_candidates(self.run_dir, self.state.next_index)
        rf.check_traces(self.run_dir, self.rows)

    def _write_run_json(self, status: str) -> None:
        c = self.scenario.campaign
        info = {
            "status": status,
            "agent": c.agent,
            "policy": self.agent.policy_label,
            "policy_dim": self.agent.space.dim,
            "seed": c.seed,
            "objective": c.objective,
            "budget": {"episodes": c.episodes, "sim_seconds": c.sim_seconds},
            "scenario": self.scenario.name,
            "run_dir": str(self.run_dir),  # as given to `run`: the report's commands work from there
            "versions": {"ast_toolkit": ast_toolkit.__version__, "jsbsim": jsbsim.__version__},
            # What each lane ran: the law's name and version, or the FMU's model, GUID and SHA-256.
            "lanes": {name: law.identity.to_dict() for name, law in lane_laws(self.scenario).items()},
            "generations": self.agent.generation,
            **self.state.run_counts(),
            "best_fitness": self.agent.best_fitness if math.isfinite(self.agent.best_fitness) else None,
            "best_max_d_deg": self.state.best_max_d,
            "first_trip": self.state.first_trip,
            "settings_sha256": settings_hash(self.settings),
            "timing": {"wall_s": self.wall_s, "trace_s": self.trace_s,
                       "trace_share": self.trace_s / self.wall_s if self.wall_s else 0.0},
        }
        if self.stop_reason is not None:
            info["stop_reason"] = self.stop_reason
        rf.write_run_json(self.run_dir, info)

    def finish(self) -> None:
        """Mark the campaign finished now: run.json's status says ``finished``, with the counts so far.

        :meth:`run` does this at the budget; a caller flying generations itself with :meth:`step`
        (and stopping early, before the budget) calls it when it stops. A finished campaign can
        still be resumed with a larger budget. It releases the run folder's lock.
        """
        self._write_run_json("finished")
        self.release()

    # -- the loop -----------------------------------------------------------------------------

    @property
    def budget_left(self) -> bool:
        c = self.scenario.campaign
        if self.agent.done:
            return False
        if c.episodes and self.state.episodes_used >= c.episodes:
            return False
        return not (c.sim_seconds and self.state.sim_seconds_used >= c.sim_seconds)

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
        except (CampaignStopped, KeyboardInterrupt):
            self.release()
            raise
        except Exception as err:
            # Our bug or the attacker's: loud, and the folder says so (one failed before its first
            # generation can be taken over by a new run; a later one resumes from its checkpoint).
            rf.mark_failed(self.run_dir, f"{type(err).__name__}: {err}"[:500])
            self.release()
            raise
        finally:
            if self._evaluator is None:
                evaluator.close()
        self.finish()
        return json.loads((self.run_dir / rf.RUN_FILE).read_text())

    def _check_invalid_streak(self) -> None:
        if self.state.invalid_streak < INVALID_STREAK:
            return
        reason, count = max(self.state.streak_reasons.items(), key=lambda kv: (kv[1], kv[0]))
        total = sum(self.state.streak_reasons.values())
        first = self.agent.generation - self.state.invalid_streak
        self.stop_reason = (f"more than half of the episodes were invalid in {self.state.invalid_streak} generations in a "
                            f"row (generations {first} to {self.agent.generation - 1}); commonest reason: {reason} "
                            f"({count} of {total} invalid episodes)")
        self._write_run_json("stopped")
        raise CampaignStopped(f"campaign stopped: {self.stop_reason}")

    def progress(self) -> Progress:
        return Progress(self.agent.generation, self.state.episodes_used, self.state.sim_seconds_used,
                        self.agent.best_fitness, self.state.best_max_d, self.state.trips, self.state.failures)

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
            Task(self.state.next_index + j, episode_seed(c.seed, self.state.next_index + j) if candidates[j].seed is None
                 else candidates[j].seed, spec, agent.wants_obs_stats, agent.wants_transitions)
            for j, spec in enumerate(specs)
        ]
        outcomes = evaluator.map(tasks, on_episode) if on_episode is not None else evaluator.map(tasks)
        judged = judge(outcomes, sc, self.requirements, self.objective)
        fitness, verdicts, descs, results = judged.fitness, judged.verdicts, judged.descriptors, judged.results
        valid_fit = [f for f in fitness if f is not None]
        metrics = agent.tell(results)
        for o in outcomes:
            if o.error is not None and on_warning is not None:
                on_warning(f"episode {o.index}: {o.error}, {o.attempts} attempt{'s' if o.attempts != 1 else ''}; "
                           "recorded invalid")
        reasons = [r for r in (invalid_reason(o) for o in outcomes) if r is not None]
        if 2 * len(reasons) > len(outcomes):
            self.state.invalid_streak += 1
            for r in reasons:
                self.state.streak_reasons[r] = self.state.streak_reasons.get(r, 0) + 1
        else:
            self.state.invalid_streak, self.state.streak_reasons = 0, {}

        t_trace = time.perf_counter()
        groups = [cand.group for cand in candidates]
        traces = self._save_traces(gen, outcomes, fitness, specs, descs, groups)
        self.trace_s += time.perf_counter() - t_trace
        for o, f, desc, v in zip(outcomes, fitness, descs, verdicts, strict=True):
            self.rows.append(rf.EpisodeRow(episode_row(self.scenario, self.episode_columns, self.requirements.names, gen, o, f, desc, traces.get(o.index), v)))
            self._account(o)
        self.state.update_best(candidates, specs, fitness, outcomes)
        self.state.next_index += len(tasks)
        self.generations.append({
            "generation": str(gen),
            "episodes": str(self.state.episodes_used),
            "sim_seconds": repr(self.state.sim_seconds_used),
            "best_fitness": repr(agent.best_fitness),
            "mean_fitness": repr(float(np.mean(valid_fit))) if valid_fit else "",
            "failures": str(self.state.failures),
            "trips": str(self.state.trips),
            "metrics": json.dumps(metrics, sort_keys=True),
        })
        rf.append_candidates(self.run_dir, gen, ((t.index, t.seed, t.policy) for t in tasks))
        self.wall_s += time.perf_counter() - t0
        self._write_generation()

    def _account(self, o: Outcome) -> None:
        self.state.episodes_used += 1
        ep = o.episode
        if ep is None:
            return
        self.state.sim_seconds_used += ep.duration_s
        if not ep.valid:  # spent budget, never a finding
            return
        self.state.best_max_d = max(self.state.best_max_d, ep.max_d_deg)
        if ep.failures:
            self.state.failures += 1
        trip = ep.oracles["monitor_trip"]
        if trip is not None:
            self.state.trips += 1
            if self.state.first_trip is None:
                self.state.first_trip = {"episode": o.index, "episodes": self.state.episodes_used,
                                   "sim_seconds": self.state.sim_seconds_used, "time_s": trip.time_s}

    def _save_traces(self, gen, outcomes, fitness, specs, descs, groups) -> dict[int, str]:
        """Trace files of this generation's chosen episodes (:class:`TraceChoice`): {episode index:
        relative path}. Candidates with a group have it in their trace's metadata."""
        c = self.scenario.campaign
        out = {}
        for j, index in sorted(self.traces.choose(outcomes, fitness, descs, groups).items()):
            rel = rf.trace_path(index)
            write_trace(self.run_dir / rel, outcomes[j].episode, self.scenario, specs[j], seed=outcomes[j].seed,
                        attacker=c.agent, extra_metadata=None if groups[j] is None else {"group": groups[j]})
            out[index] = rel
        return out

    def _write_generation(self) -> None:
        d = self.run_dir
        rf.write_tables(d, self.rows, self.generations, self.episode_columns)
        rf.write_best(d, self.state.best)
        self._write_checkpoint()
        rf.write_timing(d, self.wall_s, self.trace_s)
        self._write_run_json("running")

    def _write_checkpoint(self) -> None:
        """checkpoint.json, after appending the attacker's new history entries to history.jsonl."""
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
                rf.append_history(self.run_dir, line)
                self.state.history_lines += 1
        ckpt = self.state.checkpoint(self.agent.generation, self.traces, state)
        rf.write_checkpoint(self.run_dir, ckpt)

