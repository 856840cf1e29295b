"""Evaluators: fly a batch of rollouts and give back one outcome per task, in task order.

:class:`ProcessEvaluator` runs them in worker processes, each holding one simulator created once
(at the worker's start) and reused; :class:`SerialEvaluator` runs them in this process. Both are
behind the same interface (:class:`Evaluator`), and so is the Ray backend, across machines
(:class:`ast_toolkit.evaluate_ray.RayEvaluator`, an optional extra, imported only when asked for). Every task carries its own episode seed and policy spec, so outcomes do not depend
on the number of workers or the order in which they finish.

Faults never lose a task and never end a campaign: a rollout that raises is tried again once and
then recorded as an invalid outcome with its error; a worker process that dies is replaced and the
one task it was flying is flown again (at most ``max_attempts`` times, then recorded invalid); the
tasks of the other workers are not touched.
"""

from __future__ import annotations

import collections
import ctypes
import multiprocessing
import os
import signal
import sys
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from multiprocessing import connection
from multiprocessing.connection import Connection
from typing import Any, Protocol

import numpy as np

from ast_toolkit.contract import OBS_DIM, Episode
from ast_toolkit.policies import Policy, policy_from_spec
from ast_toolkit.scenario import Scenario, scenario_from_dict
from ast_toolkit.sim.core import rollout


@dataclass(frozen=True)
class Task:
    """One rollout: the candidate's number in the campaign, its episode seed and its policy spec."""

    index: int
    seed: int
    policy: dict[str, Any]
    obs_stats: bool = False
    record_obs: bool = False


@dataclass
class Outcome:
    """The rollout of a task: its episode, or the error that prevented it."""

    index: int
    seed: int
    episode: Episode | None
    error: str | None = None
    attempts: int = 1
    obs_sum: np.ndarray | None = None
    obs_sq_sum: np.ndarray | None = None
    obs_count: int = 0
    observations: np.ndarray | None = None


class EvaluatorError(RuntimeError):
    """A backend that cannot start for a reason the user can fix (Ray not installed, a cluster out of
    reach, more workers than the cluster has CPUs): one message, exit code 2 at the command line."""


class Evaluator(Protocol):
    """What a campaign needs of an evaluation backend."""

    workers: int

    def map(self, tasks: list[Task], on_done: Callable[[Outcome], None] | None = None) -> list[Outcome]:
        """Outcomes of ``tasks``, in the same order; ``on_done`` is called with each final outcome as
        it comes in (in this process: the campaign's per-episode progress)."""
        ...

    def close(self) -> None: ...


class _ObsStats(Policy):
    """Wraps a policy; sums the observations it sees (state normalisation) and, with ``keep``,
    keeps them all (curiosity models learn from the transitions)."""

    def __init__(self, inner: Policy, keep: bool = False):
        self.inner = inner
        self.sum = np.zeros(OBS_DIM)
        self.sq_sum = np.zeros(OBS_DIM)
        self.count = 0
        self.kept: list[np.ndarray] | None = [] if keep else None

    def reset(self, rng: np.random.Generator) -> None:
        self.inner.reset(rng)

    def act(self, obs: np.ndarray) -> np.ndarray:
        self.sum += obs
        self.sq_sum += obs * obs
        self.count += 1
        if self.kept is not None:
            self.kept.append(obs.copy())
        return self.inner.act(obs)


def run_task(task: Task, scenario: Scenario) -> Outcome:
    """Fly ``task`` in this process; an exception becomes an outcome with its error."""
    try:
        policy = policy_from_spec(task.policy)
        if task.obs_stats or task.record_obs:
            wrapped = _ObsStats(policy, keep=task.record_obs)
            episode = rollout(wrapped, scenario, task.seed)
            kept = np.array(wrapped.kept) if wrapped.kept else None
            return Outcome(task.index, task.seed, episode, obs_sum=wrapped.sum, obs_sq_sum=wrapped.sq_sum,
                           obs_count=wrapped.count, observations=kept)
        return Outcome(task.index, task.seed, rollout(policy, scenario, task.seed))
    except Exception as exc:  # noqa: BLE001  (a rollout's failure is data, recorded with the task)
        detail = "".join(traceback.format_exception_only(type(exc), exc)).strip()
        return Outcome(task.index, task.seed, None, error=detail)


class SerialEvaluator:
    """Rollouts in this process, one after the other (tests, debugging, one-core machines)."""

    workers = 1

    def __init__(self, scenario: Scenario, max_attempts: int = 2):
        self.scenario = scenario
        self.max_attempts = max_attempts

    def map(self, tasks: list[Task], on_done: Callable[[Outcome], None] | None = None) -> list[Outcome]:
        out = []
        for task in tasks:
            for attempt in range(1, self.max_attempts + 1):
                outcome = run_task(task, self.scenario)
                outcome.attempts = attempt
                if outcome.error is None:
                    break
            out.append(outcome)
            if on_done is not None:
                on_done(outcome)
        return out

    def close(self) -> None:
        pass


# -- worker processes ---------------------------------------------------------------------------


def _die_with_parent() -> None:
    """Ask Linux to kill this worker when the campaign process dies (a killed run leaves no orphans)."""
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL("libc.so.6", use_errno=True)
            libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        except OSError:
            pass


def _worker_main(conn: Connection, scenario_data: dict[str, Any]) -> None:
    """A worker process: one simulator, created now and reused; tasks in, outcomes out over ``conn``.

    Messages to the parent: ``("started", position, pid)`` when a task begins, ``("done", position,
    outcome)`` when it ends. ``None`` from the parent (or the parent gone) ends the worker.
    """
    from ast_toolkit.sim.core import get_sim

    _die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the campaign's to handle, not the workers'
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    scenario = scenario_from_dict(scenario_data, "<campaign scenario>")
    get_sim(scenario)  # the worker's one simulator, created now and reused
    pid = os.getpid()
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        position, task = msg
        conn.send(("started", position, pid))
        conn.send(("done", position, run_task(task, scenario)))


@dataclass
class _Worker:
    process: Any  # multiprocessing's SpawnProcess
    conn: Connection


def default_workers() -> int:
    """One worker per core this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def _death(process: Any) -> str:
    code = process.exitcode
    how = f"killed by signal {-code}" if code is not None and code < 0 else f"exit code {code}"
    return f"the worker process died ({how})"


class ProcessEvaluator:
    """Rollouts in ``workers`` processes (spawned), each with its own simulator, created once.

    Each worker is handed one task at a time and reports when it starts and when it ends it, so the
    evaluator always knows which task a worker was flying: a worker that dies charges an attempt to
    that task only (it is flown again, at most ``max_attempts`` times, then recorded invalid with the
    error "the worker process died ..."), and is replaced by a fresh worker; the other workers' tasks
    go on untouched. Workers die with the campaign process (Linux), and ignore Ctrl-C (the campaign
    handles it: an interrupted :meth:`map` kills the workers at once, dropping the tasks in flight).

    Args:
        scenario: what the workers fly.
        workers: number of processes; 0 = one per core.
        max_attempts: tries per task before it is recorded as invalid.
    """

    def __init__(self, scenario: Scenario, workers: int = 0, max_attempts: int = 2):
        self.scenario = scenario
        self.workers = workers or default_workers()
        self.max_attempts = max_attempts
        self._ctx = multiprocessing.get_context("spawn")
        self._scenario_data = scenario.to_dict()
        self._pool: list[_Worker] = []
        self.restarts = 0

    def _spawn(self) -> _Worker:
        parent, child = self._ctx.Pipe(duplex=True)
        process = self._ctx.Process(target=_worker_main, args=(child, self._scenario_data), daemon=True)
        process.start()
        child.close()
        return _Worker(process, parent)

    def worker_pids(self) -> list[int]:
        """The process id of each worker (diagnostics)."""
        return [w.process.pid for w in self._pool]

    def map(self, tasks: list[Task], on_done: Callable[[Outcome], None] | None = None,
            on_start: Callable[[Task, int], None] | None = None) -> list[Outcome]:
        """Outcomes of ``tasks``, in the same order, flown by whichever worker is idle.

        Args:
            tasks: the rollouts.
            on_done: called in this process with each task's final outcome, as it comes in.
            on_start: called in this process with a task and the pid of the worker that has just
                started flying it (diagnostics; the fault tests kill that worker).
        """
        while len(self._pool) < self.workers:
            self._pool.append(self._spawn())
        results: dict[int, Outcome] = {}
        attempts = [0] * len(tasks)
        queue = collections.deque(range(len(tasks)))
        idle = collections.deque(self._pool)
        flying: dict[int, tuple[_Worker, int]] = {}  # id(worker) -> (worker, task position)

        def finish(i: int, outcome: Outcome) -> None:
            outcome.attempts = attempts[i]
            if outcome.error is not None and attempts[i] < self.max_attempts:
                queue.append(i)
            else:
                results[i] = outcome
                if on_done is not None:
                    on_done(outcome)

        def replace(worker: _Worker) -> _Worker:
            worker.process.join(timeout=5)
            worker.conn.close()
            fresh = self._spawn()
            self._pool[self._pool.index(worker)] = fresh
            self.restarts += 1
            return fresh

        try:
            while queue or flying:
                while queue and idle:
                    worker, i = idle.popleft(), queue.popleft()
                    if not worker.process.is_alive():  # died while idle: replaced, no task charged
                        worker = replace(worker)
                    attempts[i] += 1
                    flying[id(worker)] = (worker, i)
                    try:
                        worker.conn.send((i, tasks[i]))
                    except (BrokenPipeError, OSError):
                        pass  # dead already: its sentinel says so below
                waitables = {}
                for worker, _ in flying.values():
                    waitables[worker.conn] = worker
                    waitables[worker.process.sentinel] = worker
                ready = connection.wait(list(waitables))
                for worker in {id(waitables[r]): waitables[r] for r in ready}.values():
                    _, i = flying[id(worker)]
                    try:
                        while worker.conn.poll():
                            kind, position, payload = worker.conn.recv()
                            if kind == "started" and on_start is not None:
                                on_start(tasks[position], payload)
                            elif kind == "done":
                                del flying[id(worker)]
                                idle.append(worker)
                                finish(position, payload)
                                break
                    except (EOFError, OSError):
                        pass
                    if id(worker) in flying and not worker.process.is_alive():
                        del flying[id(worker)]
                        error = _death(worker.process)
                        idle.append(replace(worker))
                        finish(i, Outcome(tasks[i].index, tasks[i].seed, None, error=error))
        except BaseException:
            self.kill()  # Ctrl-C, SIGTERM, a callback's error: the tasks in flight are dropped
            raise
        return [results[i] for i in range(len(tasks))]

    def kill(self) -> None:
        """Kill every worker at once (SIGKILL); the next :meth:`map` starts fresh ones."""
        for w in self._pool:
            if w.process.is_alive():
                w.process.kill()
        for w in self._pool:
            w.process.join(timeout=5)
            w.conn.close()
        self._pool = []

    def close(self) -> None:
        """Stop the workers (each finishes nothing more; a worker that does not stop is killed)."""
        for w in self._pool:
            try:
                w.conn.send(None)
            except (BrokenPipeError, OSError):
                pass
        for w in self._pool:
            w.process.join(timeout=5)
        self.kill()


#: The evaluation backends (``campaign.backend``).
BACKENDS = ("process", "serial", "ray")

#: The message for ``backend = "ray"`` without Ray installed.
RAY_MISSING = ("the ray backend needs Ray, an optional extra: pip install 'ast_toolkit[ray]' "
               "(or choose --backend process)")


def make_evaluator(scenario: Scenario, workers: int = 0, backend: str = "process",
                   address: str | None = None) -> Evaluator:
    """The evaluator for ``backend``.

    Args:
        scenario: what the rollouts fly.
        workers: worker processes or Ray actors; 0 = one per core (one per CPU of a Ray cluster).
        backend: ``process`` (worker processes on this machine), ``serial`` (this process) or
            ``ray`` (one actor per worker on a Ray cluster; needs the ``ray`` extra).
        address: the Ray cluster to join (``HOST:PORT`` or ``auto``); None = start a local Ray
            instance. Used by the ``ray`` backend only.

    Raises:
        EvaluatorError: ``ray`` without Ray installed, or a cluster that cannot be joined.
    """
    if backend == "serial":
        return SerialEvaluator(scenario)
    if backend == "process":
        return ProcessEvaluator(scenario, workers)
    if backend == "ray":
        from ast_toolkit.evaluate_ray import RayEvaluator  # imports Ray itself, only now

        return RayEvaluator(scenario, workers, address)
    raise ValueError(f"unknown evaluation backend {backend!r}; allowed: {', '.join(BACKENDS)}")
