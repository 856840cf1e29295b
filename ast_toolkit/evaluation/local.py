"""Evaluators: fly a batch of rollouts and give back one outcome per task, in task order.

:class:`ProcessEvaluator` runs them in worker processes, each holding one simulator created once
(at the worker's start) and reused; :class:`SerialEvaluator` runs them in this process. Both are
behind the same interface (:class:`ast_toolkit.evaluation.base.Evaluator`), and so is the Ray backend,
across machines (:class:`ast_toolkit.evaluation.ray.RayEvaluator`, an optional extra, imported by
:func:`make_evaluator` only when asked for; it imports :mod:`ast_toolkit.evaluation.base`, never this module).
Every task carries its own episode seed and policy spec, so outcomes do not depend on the number of
workers or the order in which they finish.

Faults never lose a task and never end a campaign: a rollout that raises is tried again once and
then recorded as an invalid outcome with its error; a worker process that dies is replaced and the
one task it was flying is flown again (at most ``max_attempts`` times, then recorded invalid); the
tasks of the other workers are not touched. Every backend decides "fly again or record invalid"
with the same policy (:class:`ast_toolkit.evaluation.base.Retries`).
"""

from __future__ import annotations

import collections
import ctypes
import multiprocessing
import os
import signal
import sys
from collections.abc import Callable
from dataclasses import dataclass
from multiprocessing import connection
from multiprocessing.connection import Connection
from typing import Any

from ast_toolkit.evaluation.base import (
    MAX_ATTEMPTS,
    Evaluator,
    Outcome,
    Retries,
    Task,
    default_workers,
    run_task,
)
from ast_toolkit.lanes import fmu_payload, provide_fmu
from ast_toolkit.scenario import Scenario, scenario_from_dict


class SerialEvaluator:
    """Rollouts in this process, one after the other (tests, debugging, one-core machines)."""

    workers = 1

    def __init__(self, scenario: Scenario, max_attempts: int = MAX_ATTEMPTS):
        self.scenario = scenario
        self.max_attempts = max_attempts

    def map(self, tasks: list[Task], on_done: Callable[[Outcome], None] | None = None) -> list[Outcome]:
        out = []
        retries = Retries(len(tasks), self.max_attempts)
        for i, task in enumerate(tasks):
            while True:
                retries.start(i)
                outcome = run_task(task, self.scenario)
                if retries.final(i, outcome):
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


def _worker_main(conn: Connection, scenario_data: dict[str, Any], fmus: dict[str, bytes]) -> None:
    """A worker process: one simulator, created now and reused; tasks in, outcomes out over ``conn``.

    Messages to the parent: ``("started", position, pid)`` when a task begins, ``("done", position,
    outcome)`` when it ends. ``None`` from the parent (or the parent gone) ends the worker.
    """
    from ast_toolkit.sim.core import get_sim

    _die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the campaign's to handle, not the workers'
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    for digest, data in fmus.items():
        provide_fmu(data, digest)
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

    def __init__(self, scenario: Scenario, workers: int = 0, max_attempts: int = MAX_ATTEMPTS):
        self.scenario = scenario
        self.workers = workers or default_workers()
        self.max_attempts = max_attempts
        self._ctx = multiprocessing.get_context("spawn")
        self._scenario_data = scenario.to_dict()
        self._fmus = fmu_payload(scenario)  # the lanes' FMUs, by digest: workers need no shared files
        self._pool: list[_Worker] = []
        self.restarts = 0

    def _spawn(self) -> _Worker:
        parent, child = self._ctx.Pipe(duplex=True)
        process = self._ctx.Process(target=_worker_main, args=(child, self._scenario_data, self._fmus), daemon=True)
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
        retries = Retries(len(tasks), self.max_attempts, on_done)
        queue = retries.queue
        idle = collections.deque(self._pool)
        flying: dict[int, tuple[_Worker, int]] = {}  # id(worker) -> (worker, task position)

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
                    retries.start(i)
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
                                retries.settle(position, payload)
                                break
                    except (EOFError, OSError):
                        pass
                    if id(worker) in flying and not worker.process.is_alive():
                        del flying[id(worker)]
                        error = _death(worker.process)
                        idle.append(replace(worker))
                        retries.settle(i, Outcome(tasks[i].index, tasks[i].seed, None, error=error))
        except BaseException:
            self.kill()  # Ctrl-C, SIGTERM, a callback's error: the tasks in flight are dropped
            raise
        return retries.results()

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
        from ast_toolkit.evaluation.ray import RayEvaluator  # imports Ray itself, only now

        return RayEvaluator(scenario, workers, address)
    raise ValueError(f"unknown evaluation backend {backend!r}; allowed: {', '.join(BACKENDS)}")
