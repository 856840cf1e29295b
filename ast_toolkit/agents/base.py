"""The attacker interface, its registry, and the search space attackers search.

One layer: every attacker is a subclass of :class:`Agent`, in a file of its own, registered by name
with :func:`register`, and built the same way::

    agent = AGENTS[name](params, space, rng)   # params: the scenario's [campaign.params]
    while not done:
        candidates = agent.ask()               # parameter vectors to roll out
        metrics = agent.tell(results)          # one Result per candidate, same order

An attacker sees parameter vectors and the fitness of each; it never touches files, logs or the
simulator (the campaign turns a vector into a policy with a :class:`~ast_toolkit.policies.params.
Parameterisation`, flies it and tells the result). :meth:`Agent.state_dict` is JSON data (lists,
numbers, strings) for checkpoints; :meth:`Agent.load_state_dict` restores it exactly, so a resumed
campaign asks for the same candidates as an uninterrupted one.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from pydantic import BaseModel, ConfigDict, ValidationError

import ast_toolkit.seeds as seeds
from ast_toolkit.fileio import to_json
from ast_toolkit.policies.params import Parameterisation


class AgentError(ValueError):
    """A user error in an attacker's configuration (bad hyper-parameter)."""


class AgentParamsError(AgentError):
    """A hyper-parameter (``campaign.params``) the attacker refuses: the scenario file's, or a --param's."""


class CallOrderError(RuntimeError):
    """ask() / tell() called out of order."""


@dataclass(frozen=True)
class Candidate:
    """One thing to roll out: a parameter vector (dim,) and optional policy settings beside it.

    ``group`` labels candidates that belong together (LEADS: the skill that proposed it, ``"skill-3"``);
    the campaign keeps and traces each group's best episode besides the overall best ones.
    ``seed``: the episode seed to fly it with (the branching search returns to a cell with the seed of
    the episode that reached it); None: the campaign's ``episode_seed(campaign seed, index)``.
    """

    theta: np.ndarray
    extra: dict[str, Any] = field(default_factory=dict)
    group: str | None = None
    seed: int | None = None


@dataclass(frozen=True)
class Result:
    """What an attacker learns of one rolled-out candidate.

    Attributes:
        fitness: the campaign objective, higher is better (see ``ast_toolkit.campaign.OBJECTIVES``).
        valid: False when the episode is invalid (its ``sim_fault`` oracle fired, its rollout raised,
            or its worker died): it is evidence of nothing. Its fitness is then a penalty, the
            generation's worst valid fitness (0 when none is valid), so that attackers that rank
            every candidate rank it last; it carries no descriptor, observations or transitions,
            and attackers keep it out of their archives and replay buffers.
        failed: True when any oracle fired (a finding).
        obs_sum, obs_sq_sum, obs_count: sums of the observations seen, for state normalisation.
        descriptor: the episode's behaviour descriptors, (4,) in [0, 1] (:mod:`ast_toolkit.measures.behaviour`).
        input_descriptor: the descriptors of its input, (5,) in [0, 1] (``INPUT_DESCRIPTORS``, the same module).
        observations: (T, 17) scaled observations the policy saw, when the attacker wants transitions.
        actions: (T, 2) the actions it took, frame by frame.
        rewards: (T,) the extrinsic reward of each frame (d, deg), with transitions.
        terminated: the episode ended in a terminal state (trip, loss of control, landed), not on
            the time limit; with transitions.
        end_reason: why the episode ended (``Episode.end_reason``: ``trip``, ``landed``,
            ``time_limit``, ...); empty for an invalid episode.
    """

    fitness: float
    valid: bool = True
    failed: bool = False
    obs_sum: np.ndarray | None = None
    obs_sq_sum: np.ndarray | None = None
    obs_count: int = 0
    descriptor: np.ndarray | None = None
    input_descriptor: np.ndarray | None = None
    observations: np.ndarray | None = None
    actions: np.ndarray | None = None
    rewards: np.ndarray | None = None
    terminated: bool = False
    end_reason: str = ""


class AgentConfig(BaseModel):
    """Base of every attacker's hyper-parameters: unknown keys are errors."""

    model_config = ConfigDict(extra="forbid", frozen=True)


def _key_path(loc: tuple) -> str:
    """A pydantic error location as the scenario's key path: ``.arms[2].share``."""
    return "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in loc)


def default_text(field: Any) -> str:
    """A hyper-parameter's default as an error message shows it (a default factory's value; a list
    of tables without the keys they leave at their defaults)."""
    value = field.get_default(call_default_factory=True)
    if isinstance(value, list) and value and all(isinstance(v, BaseModel) for v in value):
        value = [v.model_dump(exclude_defaults=True) for v in value]
    return repr(value)


class Agent:
    """Base class of the attackers.

    Args:
        params: the attacker's hyper-parameters (``[campaign.params]``), checked against ``Config``.
        space: the parameterisation of the candidates.
        rng: the attacker's generator (the campaign seeds it).

    Subclasses set ``name``, ``Config`` (an :class:`AgentConfig`), ``default_policy`` and implement
    :meth:`_ask`, :meth:`_tell` and, when they hold state beyond ``self.rng``, :meth:`_state` /
    :meth:`_load`.
    """

    name: ClassVar[str] = ""
    Config: ClassVar[type[AgentConfig]] = AgentConfig
    default_policy: ClassVar[str] = "mlp"
    needs_bounded: ClassVar[bool] = False
    #: Keys of :meth:`_state` that are lists only ever appended to (a replayed history): the
    #: campaign keeps them in an append-only file instead of rewriting them in every checkpoint.
    append_only: ClassVar[tuple[str, ...]] = ()

    def __init__(self, params: dict[str, Any], space: Parameterisation, rng: np.random.Generator):
        try:
            self.config = self.Config(**params)
        except ValidationError as err:
            problems = "; ".join(
                f"campaign.params{_key_path(e['loc'])}: {e['msg']}"
                + (f" (got {e['input']!r})" if "input" in e and e["type"] != "extra_forbidden" else "")
                for e in err.errors()
            )
            allowed = ", ".join(f"{k} ({default_text(v)})" for k, v in self.Config.model_fields.items())
            raise AgentParamsError(f"attacker {self.name!r}: {problems}. Allowed keys (defaults): {allowed}") from None
        if self.needs_bounded and not space.bounded:
            raise AgentError(
                f"attacker {self.name!r} needs a bounded parameterisation (campaign.policy = \"tone\"), "
                f"not {space.name!r}"
            )
        self.space = space
        self.rng = rng
        self.generation = 0
        self._asked: list[Candidate] | None = None
        self.best_theta: np.ndarray | None = None
        self.best_fitness = -np.inf

    # -- the interface ------------------------------------------------------------------------

    def ask(self) -> list[Candidate]:
        """The candidates of the next generation (asking twice without telling is an error)."""
        if self._asked is not None:
            raise CallOrderError(f"{self.name}: ask() was called twice without tell() in between")
        self._asked = list(self._ask())
        return self._asked

    def tell(self, results: Sequence[Result]) -> dict[str, float]:
        """Learn from the results of the last ask(), one per candidate; return namespaced metrics."""
        if self._asked is None:
            raise CallOrderError(f"{self.name}: tell() was called without calling ask() first")
        if len(results) != len(self._asked):
            raise ValueError(f"{self.name}: {len(self._asked)} candidates were asked, {len(results)} told")
        asked, self._asked = self._asked, None
        fit = np.array([r.fitness for r in results], dtype=np.float64)
        valid = np.array([r.valid for r in results], dtype=bool)
        if valid.any():  # an invalid candidate is never the best, whatever its penalty fitness
            i = int(np.argmax(np.where(valid, fit, -np.inf)))
            if fit[i] > self.best_fitness:
                self.best_fitness = float(fit[i])
                self.best_theta = asked[i].theta.copy()
        metrics = {
            "search/generation": float(self.generation),
            "search/best_fitness": self.best_fitness,
            "search/mean_fitness": float(fit.mean()),
        }
        metrics.update(self._tell(asked, list(results), fit))
        self.generation += 1
        return metrics

    @property
    def wants_obs_stats(self) -> bool:
        """True when :meth:`tell` uses the observation sums of the results (state normalisation)."""
        return False

    @property
    def wants_transitions(self) -> bool:
        """True when :meth:`tell` learns from the results' observations and actions."""
        return False

    @property
    def done(self) -> bool:
        """True when the attacker has nothing left to ask (e.g. a grid fully evaluated)."""
        return False

    @property
    def policy_label(self) -> str:
        """What its candidates are, as run.json's ``policy`` and the reports name it: the
        parameterisation's name (``mlp + parity`` with the parity input; a portfolio: its arms)."""
        return self.space.label

    def check_state(self, state: dict[str, Any]) -> None:
        """Refuse a :meth:`state_dict` of another setting of this attacker before it is loaded (none here).

        Raises:
            AgentError: ``state`` was written with a setting this attacker cannot continue from.
        """

    def state_dict(self) -> dict[str, Any]:
        """JSON data that :meth:`load_state_dict` restores exactly."""
        if self._asked is not None:
            raise CallOrderError(f"{self.name}: state_dict() between ask() and tell(); tell first")
        return to_json({
            "name": self.name,
            "generation": self.generation,
            "rng": self.rng.bit_generator.state,
            "best_theta": self.best_theta,
            "best_fitness": self.best_fitness if np.isfinite(self.best_fitness) else None,
            "agent": self._state(),
        })

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if state.get("name") != self.name:
            raise AgentError(f"checkpoint is of attacker {state.get('name')!r}, not {self.name!r}")
        self.generation = int(state["generation"])
        self.rng.bit_generator.state = state["rng"]
        self.best_theta = None if state["best_theta"] is None else np.asarray(state["best_theta"], dtype=np.float64)
        self.best_fitness = -np.inf if state["best_fitness"] is None else float(state["best_fitness"])
        self._asked = None
        self._load(state["agent"])

    # -- for subclasses -----------------------------------------------------------------------

    def _ask(self) -> list[Candidate]:
        raise NotImplementedError

    def _tell(self, asked: list[Candidate], results: list[Result], fitness: np.ndarray) -> dict[str, float]:
        raise NotImplementedError

    def _state(self) -> dict[str, Any]:
        return {}

    def _load(self, state: dict[str, Any]) -> None:
        pass

    def _initial_mean(self) -> np.ndarray:
        return np.zeros(self.space.dim)


#: Attackers by name, filled by :func:`register` as each attacker module is imported; the package
#: :mod:`ast_toolkit.agents` imports every one, so the registry is full once this module is importable.
AGENTS: dict[str, type[Agent]] = {}


def register(cls: type[Agent]) -> type[Agent]:
    """Class decorator: add an attacker to :data:`AGENTS` under ``cls.name``."""
    if not cls.name or cls.name in AGENTS:
        raise ValueError(f"attacker name {cls.name!r} is empty or taken")
    AGENTS[cls.name] = cls
    return cls


def make_agent(name: str, params: dict[str, Any], space: Parameterisation, seed: int) -> Agent:
    """The attacker ``name`` with its generator seeded from ``seed``."""
    if name not in AGENTS:
        raise AgentError(f"unknown attacker {name!r}; allowed: {', '.join(sorted(AGENTS))}")
    return AGENTS[name](params, space, np.random.default_rng(np.random.SeedSequence([seed, seeds.AGENT])))
