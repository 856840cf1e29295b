"""What a generation's episodes are worth: fitness, requirement verdicts, descriptors, and the
:class:`~ast_toolkit.agents.base.Result` each tells the attacker.

The requirements (:mod:`ast_toolkit.requirements`) are evaluated on every valid episode, in the
campaign's process: a falsified one is marked as an event of the episode (a failure for the
counters, the trace choice and the trace), and with ``campaign.objective = "robustness"`` the same
verdicts give the fitness; otherwise the fitness is the scenario's objective
(:mod:`ast_toolkit.measures.objectives`). An invalid episode has no fitness (None): it tells the
attacker only that it is invalid, with the generation's worst valid fitness as its penalty, and no
descriptor, observations or transitions.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ast_toolkit.agents.base import Result
from ast_toolkit.contract import Episode
from ast_toolkit.evaluation.base import Outcome
from ast_toolkit.measures.behaviour import DESCRIPTORS, descriptors, input_descriptors
from ast_toolkit.requirements import Requirements, Verdict, mark_falsified, robustness_fitness
from ast_toolkit.scenario import Scenario

_F_U = DESCRIPTORS.index("f_u")  # the input's dominant frequency, in both descriptor sets


@dataclass(frozen=True)
class Judged:
    """One generation judged, a list entry per outcome, in order."""

    fitness: list[float | None]
    """the fitness, None for an invalid episode"""
    verdicts: list[list[Verdict] | None]
    """the requirements' verdicts (None: invalid, or no requirement)"""
    descriptors: list[np.ndarray | None]
    """the behaviour descriptors (:mod:`ast_toolkit.measures.behaviour`), None for an invalid episode"""
    results: list[Result]
    """what the attacker is told"""


def judge(outcomes: list[Outcome], scenario: Scenario, requirements: Requirements,
          objective: Callable[[Episode, Scenario], float]) -> Judged:
    """Judge a generation's ``outcomes`` (see the module docstring)."""
    c = scenario.campaign
    fitness: list[float | None] = []
    verdicts: list[list[Verdict] | None] = []
    for o in outcomes:
        ok = o.episode is not None and o.episode.valid
        v = requirements.evaluate_episode(o.episode) if ok and requirements.names else None
        if v is not None:
            mark_falsified(o.episode, v, requirements.formulas)
        verdicts.append(v)
        if not ok:
            fitness.append(None)
        elif c.objective == "robustness":
            fitness.append(robustness_fitness(v, c.requirement))
        else:
            fitness.append(objective(o.episode, scenario))
    valid_fit = [f for f in fitness if f is not None]
    worst = min(valid_fit) if valid_fit else 0.0
    # Once per episode: the attacker, the episodes table and the trace choice all use them.
    descs = [None if f is None else descriptors(o.episode, scenario) for o, f in zip(outcomes, fitness, strict=True)]
    results = [
        Result(
            fitness=worst if f is None else f,
            valid=f is not None,
            failed=bool(f is not None and o.episode.failures),
            obs_sum=None if f is None else o.obs_sum, obs_sq_sum=None if f is None else o.obs_sq_sum,
            obs_count=0 if f is None else o.obs_count,
            descriptor=None if f is None else desc,
            input_descriptor=None if f is None else input_descriptors(o.episode, f_u=float(desc[_F_U])),
            observations=None if f is None else o.observations,
            actions=None if f is None or o.observations is None else np.stack(
                [o.episode["action_u"], o.episode["action_delay"]], axis=1),
            rewards=None if f is None or o.observations is None else o.episode["d_deg"].copy(),
            terminated=bool(f is not None and o.episode.end_reason != "time_limit"),
            end_reason="" if f is None else o.episode.end_reason,
        )
        for o, f, desc in zip(outcomes, fitness, descs, strict=True)
    ]
    return Judged(fitness, verdicts, descs, results)
