"""The Ray backend: rollouts on long-lived Ray actors, on this machine or across a cluster.

:class:`RayEvaluator` is an :class:`~ast_toolkit.evaluation.local.Evaluator` like the process backend:
one actor per worker slot, each holding its own scenario and simulator, created once in the
actor's constructor and reused for every task. Only the :class:`~ast_toolkit.evaluation.local.Task`
(index, episode seed, policy spec as JSON-like data) goes out and only the
:class:`~ast_toolkit.evaluation.local.Outcome` (the episode record) comes back; traces are written by the
campaign, on the driver, as with the other backends. Tasks are handed to whichever actor is idle,
one at a time, so a slow node never holds up the rest; outcomes come back in task order and,
every task carrying its own seed, do not depend on the number of actors.

Faults: a rollout that raises is tried again once, then recorded invalid (as with the process
backend); an actor that dies (its process killed, its node lost) is killed for good, replaced by a
fresh one and its task flown again, each task at most ``max_attempts`` times, so no episode is
lost or doubled. An actor whose constructor fails (ast_toolkit or JSBSim missing on a node) is a
deployment error and stops the campaign with its message.

Ray is an optional extra (``pip install 'ast_toolkit[ray]'``) and is imported only when a
:class:`RayEvaluator` is made.
"""

from __future__ import annotations

import collections
import logging
import os
import re
import socket
import sys
from collections.abc import Callable
from types import ModuleType
from typing import Any

from ast_toolkit.evaluation.base import (
    MAX_ATTEMPTS,
    EvaluatorError,
    Outcome,
    Retries,
    Task,
    default_workers,
    run_task,
)
from ast_toolkit.lanes import fmu_payload, provide_fmu
from ast_toolkit.scenario import Scenario, scenario_from_dict

#: The message for ``backend = "ray"`` without Ray installed.
RAY_MISSING = ("the ray backend needs Ray, an optional extra: pip install 'ast_toolkit[ray]' "
               "(or choose --backend process)")

#: Object store of a local Ray instance, bytes. Ray's default reserves 30 % of the memory; an
#: outcome is a few MB at most and is fetched as soon as it is ready.
LOCAL_OBJECT_STORE_BYTES = 256 * 2**20

#: Ray on Linux turns 127.0.0.1 into the machine's routable address, and listens on every
#: interface, unless multi-node clusters are switched off with this variable, which Ray reads once,
#: when it is imported. A local instance needs no network, so it is kept on the loopback interface.
LOCAL_ONLY_ENV = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"

#: Seconds to wait for a TCP connection to a cluster's head before saying it is out of reach.
CONNECT_TIMEOUT_S = 5.0

_HOST_PORT = re.compile(r"^\[?(?P<host>[^\[\]]+?)\]?:(?P<port>\d{1,5})$")


def _import_ray(local_only: bool) -> ModuleType:
    """Ray, imported now; ``local_only`` keeps a local instance off the network (see LOCAL_ONLY_ENV)."""
    if local_only and "ray" not in sys.modules:
        os.environ.setdefault(LOCAL_ONLY_ENV, "0")
    try:
        import ray
    except ImportError as err:
        if err.name != "ray":  # Ray is there but broken: not the user's missing extra
            raise
        raise EvaluatorError(RAY_MISSING) from None
    return ray


def _check_reachable(address: str) -> None:
    """Fail fast, with one message, when nothing answers at ``HOST:PORT`` (Ray itself retries for minutes)."""
    m = _HOST_PORT.match(address)
    if m is None:
        raise EvaluatorError(f"campaign.address {address!r}: expected HOST:PORT (the head's `ray start --head "
                             "--port`) or auto")
    try:
        with socket.create_connection((m["host"], int(m["port"])), timeout=CONNECT_TIMEOUT_S):
            pass
    except OSError as err:
        raise EvaluatorError(f"campaign.address {address!r}: no Ray head answers there ({err}); start one with "
                             "`ray start --head` on that node, or correct --address") from None


class RolloutActor:
    """One worker slot on a Ray node: its scenario and its simulator, created once, reused.

    Made a Ray actor by :class:`RayEvaluator` (``ray.remote(RolloutActor)``); plain Python here.

    Args:
        scenario_data: the scenario as plain data (:meth:`Scenario.to_dict`).
    """

    def __init__(self, scenario_data: dict[str, Any], fmus: dict[str, bytes]):
        from ast_toolkit.sim.core import get_sim

        for digest, data in fmus.items():  # checked against their digests before any lane is built
            provide_fmu(data, digest)
        self.scenario = scenario_from_dict(scenario_data, "<campaign scenario>")
        get_sim(self.scenario)  # the actor's one simulator, created now and reused

    def pid(self) -> int:
        """The actor's process id (diagnostics, and the tests that kill it)."""
        return os.getpid()

    def run(self, task: Task) -> Outcome:
        """Fly ``task``; a rollout's exception comes back as an outcome with its error."""
        return run_task(task, self.scenario)


class RayEvaluator:
    """Rollouts on ``workers`` Ray actors, each with its own simulator, created once.

    Without ``address`` it starts a local Ray instance sized to this machine (one CPU per core, or
    ``workers`` if more), with a small object store, no dashboard, on the loopback interface; with
    one it joins that cluster. A Ray connection that this process already had is used as it is.
    :meth:`close` kills the actors and shuts down the Ray instance it started (of a cluster it
    joined, it only leaves).

    Args:
        scenario: what the actors fly.
        workers: number of actors (each takes one CPU); 0 = one per CPU of the cluster (of this
            machine for a local instance).
        address: the cluster's head, ``HOST:PORT`` (the port of ``ray start --head``), or ``auto``
            (the cluster this node belongs to); None = a local instance.
        max_attempts: tries per task (a rollout that raises, an actor that dies) before it is
            recorded invalid.

    Raises:
        EvaluatorError: Ray not installed, no cluster at ``address``, or more workers than the
            cluster has CPUs.
    """

    def __init__(self, scenario: Scenario, workers: int = 0, address: str | None = None,
                 max_attempts: int = MAX_ATTEMPTS):
        self.scenario = scenario
        self.max_attempts = max_attempts
        self.restarts = 0
        self._scenario_data = scenario.to_dict()
        self._fmus = fmu_payload(scenario)  # the lanes' FMUs, by digest: workers need no shared files
        self._actors: list[Any] = []
        ray = self._ray = _import_ray(local_only=address is None)
        self._owns_connection = not ray.is_initialized()
        if self._owns_connection:
            if address is None:
                ray.init(address="local", num_cpus=max(workers, default_workers()),
                         object_store_memory=LOCAL_OBJECT_STORE_BYTES, include_dashboard=False,
                         logging_level=logging.WARNING)
            else:
                if address != "auto":
                    _check_reachable(address)
                try:
                    ray.init(address=address, logging_level=logging.WARNING)
                except ConnectionError as err:
                    raise EvaluatorError(f"campaign.address {address!r}: cannot join the Ray cluster ({err})") from None
        cpus = int(ray.cluster_resources().get("CPU", 0))
        self.workers = workers or max(1, cpus)
        if self.workers > cpus:
            self.close()
            raise EvaluatorError(f"campaign.workers = {self.workers}, but the Ray cluster has {cpus} CPUs: ask for "
                                 f"at most {cpus}, or 0 for one actor per CPU")
        self._actor_class = ray.remote(num_cpus=1, max_restarts=0)(RolloutActor)
        self._actors = [self._new_actor() for _ in range(self.workers)]

    def _new_actor(self) -> Any:
        return self._actor_class.remote(self._scenario_data, self._fmus)

    def _replace(self, slot: int) -> None:
        """Kill the actor of ``slot`` for good (it may be only unreachable) and start a fresh one."""
        self._ray.kill(self._actors[slot])
        self._actors[slot] = self._new_actor()
        self.restarts += 1

    def actor_pids(self) -> list[int]:
        """The process id of each actor, by slot (waits for the actors to be up)."""
        return self._ray.get([a.pid.remote() for a in self._actors])

    def map(self, tasks: list[Task], on_done: Callable[[Outcome], None] | None = None) -> list[Outcome]:
        """Outcomes of ``tasks``, in the same order, flown by whichever actor is idle.

        ``on_done`` is called on the driver with each task's final outcome as it comes in. An actor
        that dies charges an attempt to the one task it was flying, no other. An interrupted map
        (Ctrl-C) kills the actors at once: the tasks in flight are dropped.
        """
        if not self._actors:
            raise RuntimeError("RayEvaluator.map() after close()")
        retries = Retries(len(tasks), self.max_attempts, on_done)
        try:
            self._fly(tasks, retries)
        except BaseException:
            self.close()  # Ctrl-C, SIGTERM: the actors go at once, the tasks in flight with them
            raise
        return retries.results()

    def _fly(self, tasks: list[Task], retries: Retries) -> None:
        ray = self._ray
        queue = retries.queue
        idle = collections.deque(range(len(self._actors)))
        running: dict[Any, tuple[int, int]] = {}  # object ref -> (actor slot, task position)
        while queue or running:
            while queue and idle:
                slot, i = idle.popleft(), queue.popleft()
                retries.start(i)
                running[self._actors[slot].run.remote(tasks[i])] = (slot, i)
            [ref], _ = ray.wait(list(running), num_returns=1)
            slot, i = running.pop(ref)
            try:
                outcome = ray.get(ref)
            except ray.exceptions.RayActorError as err:
                if err.actor_init_failed:
                    raise EvaluatorError(f"a Ray actor could not start its simulator (is this version of "
                                         f"ast_toolkit installed on every node?): {err}") from None
                self._replace(slot)
                outcome = Outcome(tasks[i].index, tasks[i].seed, None, error="the Ray actor died")
            idle.append(slot)
            retries.settle(i, outcome)

    def close(self) -> None:
        """Kill the actors; shut down the Ray instance this evaluator started (leave a joined cluster)."""
        for actor in self._actors:
            self._ray.kill(actor)
        self._actors = []
        if self._owns_connection and self._ray.is_initialized():
            self._ray.shutdown()
        self._owns_connection = False
