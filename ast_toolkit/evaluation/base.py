"""What every evaluation backend shares: the task, its outcome, the backend's interface, one rollout
in this process, and the retry policy ("fly again, or record invalid").

The backends (:mod:`ast_toolkit.evaluation.local`'s processes and the serial one, and
:mod:`ast_toolkit.evaluation.ray`'s Ray actors) import this module and none imports another's, but
for :func:`ast_toolkit.evaluation.local.make_evaluator`, which imports the Ray backend lazily.
"""

from __future__ import annotations

import collections
import os
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from ast_toolkit.contract import OBS_DIM, Episode
from ast_toolkit.policies import Policy, policy_from_spec
from ast_toolkit.scenario import Scenario
from ast_toolkit.sim.core import rollout

#: Tries per task (a rollout that raises, a worker or an actor that dies) before it is recorded invalid.
MAX_ATTEMPTS = 2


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


class Retries:
    """The retry policy of one :meth:`Evaluator.map`: counts each task's attempts and says, of each
    outcome, whether the task is flown again (an error, attempts left) or the outcome is final
    (the episode, or the error recorded invalid after ``max_attempts``). For the pool evaluators it
    also keeps the queue of tasks to fly and the final outcomes (:meth:`settle`, :meth:`results`).

    Args:
        tasks: the number of tasks of the map.
        max_attempts: tries per task before its error is final.
        on_done: called with each final outcome as :meth:`settle` records it.
    """

    def __init__(self, tasks: int, max_attempts: int = MAX_ATTEMPTS,
                 on_done: Callable[[Outcome], None] | None = None):
        self.max_attempts = max_attempts
        self.attempts = [0] * tasks
        self.queue: collections.deque[int] = collections.deque(range(tasks))  # task positions still to fly
        self._results: dict[int, Outcome] = {}
        self._on_done = on_done

    def start(self, i: int) -> None:
        """Task ``i`` is flown (once more)."""
        self.attempts[i] += 1

    def final(self, i: int, outcome: Outcome) -> bool:
        """Stamp ``outcome`` with its attempts; True when it is task ``i``'s final outcome, False when
        the task is to be flown again."""
        outcome.attempts = self.attempts[i]
        return outcome.error is None or self.attempts[i] >= self.max_attempts

    def settle(self, i: int, outcome: Outcome) -> None:
        """Task ``i`` came back with ``outcome``: back into the queue to be flown again, or recorded
        as its final outcome (and ``on_done`` called)."""
        if not self.final(i, outcome):
            self.queue.append(i)
            return
        self._results[i] = outcome
        if self._on_done is not None:
            self._on_done(outcome)

    def results(self) -> list[Outcome]:
        """The final outcomes, in task order (every task settled)."""
        return [self._results[i] for i in range(len(self.attempts))]


def default_workers() -> int:
    """One worker per core this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)
