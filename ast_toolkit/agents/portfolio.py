"""A portfolio of attackers that switches between them, generation by generation.

No one search finds every mechanism. Measured on the default scenario (``ast-toolkit bench
mechanisms``, 3 seeds; reports/benchmarks/mechanisms/measurements.md): CMA-ES on ``fourier`` climbs d to the
integrator-drift trip within 2 to 41 episodes, but reaches the high-frequency trip only after 169 to
479 and the mode mismatch in none of the 3 seeds in 1,008; CMA-ES on ``tone`` (amplitude,
frequency, delay: 3 numbers) climbs to the high-frequency corner (the top frequency, full
amplitude, the largest delay) in 33 to 129 of its episodes; and no climb on d leads to the mode
mismatch, whose near misses hold d far below the threshold: CMA-ES on ``event`` tripped none of 120
episodes, while random event-timed candidates trip it about once in 70 (13 trips in 920 episodes
over five campaigns, from 4 in 150 to none in 260). The portfolio runs several attackers side by side, each on its own
parameterisation and with its own state, and gives each generation to the arm that has used the
least of its share of the episodes so far (ties: the first arm).

The default arms (:func:`_default_arms`) are those three, two of the input families engineers
test first (:mod:`ast_toolkit.policies.families`): random square waves and bang-bang, and random
steps, pulses and doublets, for the defects that give no signal until an input crosses a line (a
limiter one lane reaches, a mode threshold one lane crosses), where a climb on d has nothing to
follow; and the battery (:mod:`ast_toolkit.policies.battery`): grid search over the 139 scripted
attacks, each flown once, for the defects a held full-authority input or a lane-rate bang-bang
trips and random draws reach seldom. The two CMA-ES arms cover their box by a scrambled Sobol'
sequence after a generation whose fitness is flat (``flat = "sobol"``), and the tone arm flies the
8 corners of its box first (``corners = true``: full amplitude, the top frequency, the largest
delay), the boundary values a robustness test plan tries first. Shares 1, 1, 2, 1, 1 and
:data:`BATTERY_SHARE` (6): the battery arm takes about half of the episodes until it has flown its
attacks (by about episode 280), then retires. The search arms are chosen on the mutation
benchmark's tuning half; the battery arm was added after the first two held-out halves had been
scored, so the third held-out half scores the default (reports/benchmarks/mutants/). The earlier
defaults (the five search arms; the first three arms with shares 1, 1, 2 and no coverage) are
reachable by naming them in ``arms``.

Configuration (``[campaign.params]``)::

    [[campaign.params.arms]]
    agent = "go_explore"            # any attacker but portfolio
    share = 1.0                     # its share of the episodes (relative)
    [[campaign.params.arms]]
    agent = "cmaes"
    policy = "fourier"              # its parameterisation (default: the attacker's own)
    params = { population = 12 }    # its hyper-parameters

So with two arms of share 1 each gets half of the budget, in alternating generations.

Each arm's candidates carry their parameterisation's name (``extra["space"]``) so the campaign's
``portfolio`` parameterisation builds their policies, and the arm's name as their group (each arm's
best episode is traced, the arm in the trace's metadata); their own seeds (Go-Explore's returns)
pass through. Each arm learns from its own candidates' results only. The state is every arm's state;
the arms' append-only histories (CMA-ES's, Go-Explore's flights) stay append-only, under keys
``arm<i>.<key>``, so checkpoints do not grow with the campaign. Invalid results reach the arm that
asked for them, which treats them as it does alone.
"""

from __future__ import annotations

from typing import Any, ClassVar, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

import ast_toolkit.seeds as seeds
from ast_toolkit.agents.base import (
    AGENTS,
    Agent,
    AgentConfig,
    AgentError,
    AgentParamsError,
    Candidate,
    Result,
    register,
)
from ast_toolkit.agents.coverage import MAX_CORNER_DIM, Cover, NoveltyCover, corners, is_flat
from ast_toolkit.agents.torch_codec import OlderCheckpointError
from ast_toolkit.policies.battery import BATTERY_SIZE


class ArmConfig(BaseModel):
    """One arm of the portfolio."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    agent: str = Field(min_length=1)
    """the attacker's name (any but portfolio)"""
    policy: str | None = None
    """its parameterisation; None = the attacker's default"""
    params: dict[str, Any] = Field(default_factory=dict)
    """its hyper-parameters"""
    share: float = Field(1.0, gt=0.0, le=1000.0)
    """its share of the episodes, relative to the other arms'"""
    flat: Literal["climb", "sobol", "halton", "novelty"] = "climb"
    """after a generation whose every valid fitness is within flat_tol of zero: climb on (its
    attacker's own next generation), or cover its box [-1, 1]^dim with the next points of a
    scrambled Sobol' or Halton sequence, or with novelty search over the inputs' own descriptors
    (:mod:`ast_toolkit.agents.coverage`), as many as that generation held, until one shows a spread"""
    flat_tol: float = Field(0.1, ge=0.0, le=1000.0)
    """the tolerance of a flat generation, in fitness units (deg of d for the default objective)"""
    corners: bool = False
    """fly the corners of its box first: one generation of the 2^dim boundary values (every
    coordinate at -1 or +1; a box of at most 6 dimensions), before its attacker's first, not told to
    its attacker"""


#: The battery arm's share: as many episodes as the other default arms together, so it has flown all
#: of its attacks by about twice :data:`~ast_toolkit.policies.battery.BATTERY_SIZE` episodes (within
#: the main job's 300), and then retires.
BATTERY_SHARE = 6.0


def _default_arms() -> list[ArmConfig]:
    return [ArmConfig(agent="cmaes", policy="fourier", flat="sobol"),
            ArmConfig(agent="cmaes", policy="tone", flat="sobol", corners=True),
            ArmConfig(agent="random", policy="event", share=2.0),
            ArmConfig(agent="random", policy="square"), ArmConfig(agent="random", policy="pulse"),
            ArmConfig(agent="grid", policy="battery", params={"points": BATTERY_SIZE}, share=BATTERY_SHARE)]


class PortfolioConfig(AgentConfig):
    arms: list[ArmConfig] = Field(default_factory=_default_arms, min_length=1, max_length=16)
    """the attackers, in order (default: cmaes on fourier and on tone, each covering by Sobol' after a flat
    generation; random on event, square and pulse; grid over the battery, each attack once; shares 1, 1,
    2, 1, 1, 6)"""


@register
class Portfolio(Agent):
    name = "portfolio"
    Config = PortfolioConfig
    default_policy = "portfolio"
    DEGENERATE: ClassVar[dict | None] = None  # no step size of its own: its arms have theirs

    def __init__(self, params, space, rng):
        super().__init__(params, space, rng)
        if space.sub is None:
            raise AgentError(f"attacker {self.name!r} flies the portfolio parameterisation (leave campaign.policy "
                             f"out; set each arm's policy in campaign.params.arms), not {space.name!r}")
        self.arms: list[Agent] = []
        self.spaces: list[str] = []
        self.covers: list[Any] = []  # per arm: None (it climbs on), or (method, dim, seed), then its Cover
        for i, arm in enumerate(self.config.arms):
            where = f"campaign.params.arms[{i}]"
            if arm.agent == self.name or arm.agent not in AGENTS:
                allowed = ", ".join(sorted(n for n in AGENTS if n != self.name))
                raise AgentParamsError(f"attacker {self.name!r}: {where}.agent = {arm.agent!r}: allowed: {allowed}")
            cls = AGENTS[arm.agent]
            policy = arm.policy or cls.default_policy
            try:
                sub = space.sub(policy)
            except ValueError as err:
                raise AgentParamsError(f"attacker {self.name!r}: {where}.policy = {policy!r}: {err}") from None
            arm_seed = int(rng.integers(2**31 - 1))
            arm_rng = np.random.default_rng(np.random.SeedSequence([arm_seed, i]))
            self.covers.append(None if arm.flat == "climb" else (arm.flat, sub.dim, arm_seed))
            if arm.corners and not (sub.bounded and sub.dim <= MAX_CORNER_DIM):
                raise AgentParamsError(
                    f"attacker {self.name!r}: {where}.corners = true: the corners of {sub.name!r} "
                    f"({'unbounded' if not sub.bounded else f'{sub.dim} dimensions'}) cannot be flown; "
                    f"allowed: a bounded parameterisation of at most {MAX_CORNER_DIM} dimensions (tone)")
            try:
                self.arms.append(cls(dict(arm.params), sub, arm_rng))
            except AgentError as err:
                # the arm's own keys, as this scenario spells them
                inner = str(err).replace("campaign.params", f"{where}.params").replace("campaign.policy", f"{where}.policy")
                raise AgentParamsError(f"attacker {self.name!r}, {where}: {inner}") from None
            self.spaces.append(sub.name)
        self.episodes = [0] * len(self.arms)
        self.current = 0
        self._cover_args, self.covers = self.covers, [None if c is None else self._cover(i, *c)
                                                      for i, c in enumerate(self.covers)]
        self.flat_next = [False] * len(self.arms)  # the arm's last generation was flat
        self.last_size = [0] * len(self.arms)
        self.covering = False  # the generation asked is a cover, not the arm's own
        # per arm: its corners are still to fly (None: it flies none)
        self.corners_next: list[bool | None] = [True if a.corners else None for a in self.config.arms]
        self.cornering = False  # the generation asked is the arm's corners
        self.append_only = tuple(f"arm{i}.{k}" for i, a in enumerate(self.arms) for k in a.append_only) + tuple(
            f"arm{i}.novelty" for i, c in enumerate(self.covers) if isinstance(c, NoveltyCover))

    @staticmethod
    def _cover(i: int, method: str, dim: int, arm_seed: int, drawn: int = 0) -> Cover | NoveltyCover:
        """Arm ``i``'s coverage, seeded from its own seed (the seed-streams table: COVERAGE)."""
        seed = np.random.SeedSequence([arm_seed, i, seeds.COVERAGE])
        return NoveltyCover(dim, seed) if method == "novelty" else Cover(method, dim, seed, drawn=drawn)

    def _next_arm(self) -> int:
        """The arm that has used the least of its share (ties: the first), among those not done."""
        live = [i for i, a in enumerate(self.arms) if not a.done]
        shares = [arm.share for arm in self.config.arms]
        return min(live, key=lambda i: (self.episodes[i] / shares[i], i))

    @property
    def done(self) -> bool:
        return all(a.done for a in self.arms)

    @property
    def policy_label(self) -> str:
        """The arms and their shares; for the default arms ``arms cmaes/fourier+sobol,
        cmaes/tone+corners+sobol, random/event, random/square, random/pulse, grid/battery; shares 1, 1, 2, 1, 1,
        6``."""
        return f"arms {', '.join(self._arm_names())}; shares " + ", ".join(f"{a.share:g}" for a in self.config.arms)

    @property
    def wants_obs_stats(self) -> bool:
        return self.arms[self.current].wants_obs_stats

    @property
    def wants_transitions(self) -> bool:
        return self.arms[self.current].wants_transitions

    def _ask(self) -> list[Candidate]:
        i = self.current = self._next_arm()
        label = self.config.arms[i].agent if [a.agent for a in self.config.arms].count(
            self.config.arms[i].agent) == 1 else f"{self.config.arms[i].agent}-{i}"
        cover = self.covers[i]
        self.cornering = bool(self.corners_next[i])
        self.covering = not self.cornering and cover is not None and self.flat_next[i] and self.last_size[i] > 0
        if self.cornering:
            return [Candidate(theta, {"space": self.spaces[i]}, group=label)
                    for theta in corners(self.arms[i].space.dim)]
        if self.covering:
            return [Candidate(theta, {"space": self.spaces[i]}, group=label) for theta in cover.draw(self.last_size[i])]
        asked = self.arms[i].ask()
        self.last_size[i] = len(asked)
        return [Candidate(c.theta, {"space": self.spaces[i], **c.extra},
                          group=label if c.group is None else f"{label}/{c.group}", seed=c.seed)
                for c in asked]

    def _tell(self, asked: list[Candidate], results: list[Result], fitness: np.ndarray) -> dict[str, float]:
        i = self.current
        self.episodes[i] += len(results)
        cover = self.covers[i]
        if isinstance(cover, NoveltyCover):  # every candidate the arm flies, whoever chose it
            for c, r in zip(asked, results, strict=True):
                if r.valid and r.input_descriptor is not None:
                    cover.add(c.theta, r.input_descriptor)
        flat = is_flat(fitness, np.array([r.valid for r in results]), self.config.arms[i].flat_tol)
        if self.cornering:  # the boundary values: the arm's own climb has not begun
            self.corners_next[i] = False
            return {f"portfolio/arm{i}/corners_best_fitness": float(np.max(fitness)), "portfolio/arm": float(i)}
        if self.covering:  # the arm's own state stays where its climb left it
            self.flat_next[i] = flat
            return {f"portfolio/arm{i}/cover_best_fitness": float(np.max(fitness)), "portfolio/arm": float(i)}
        metrics = self.arms[i].tell(results)
        self.flat_next[i] = flat
        out = {f"portfolio/arm{i}/{k.split('/', 1)[-1]}": v for k, v in metrics.items()}
        out["portfolio/arm"] = float(i)
        return out

    def _state(self) -> dict[str, Any]:
        state: dict[str, Any] = {"episodes": list(self.episodes), "current": self.current, "arms": [],
                                 "arm_names": self._arm_names()}
        for i, arm in enumerate(self.arms):
            s = arm.state_dict()
            inner = dict(s["agent"])
            for key in arm.append_only:
                state[f"arm{i}.{key}"] = inner.pop(key)
            state["arms"].append({**s, "agent": inner})
        if any(c is not None for c in self.covers):
            state["cover"] = {"flat_next": list(self.flat_next), "last_size": list(self.last_size),
                              "drawn": [c.drawn if isinstance(c, Cover) else 0 for c in self.covers],
                              "seeds": [None if c is None else c[2] for c in self._cover_args]}
            for i, c in enumerate(self.covers):
                if isinstance(c, NoveltyCover):
                    state["cover"].setdefault("rng", {})[str(i)] = c.rng.bit_generator.state
                    state[f"arm{i}.novelty"] = [list(row) for row in c.rows]
        if any(c is not None for c in self.corners_next):
            state["corners_next"] = list(self.corners_next)
        return state

    def _arm_names(self) -> list[str]:
        return [f"{arm.name}/{space}" + ("+corners" if c.corners else "")
                + ("" if c.flat == "climb" else f"+{c.flat}")
                for arm, space, c in zip(self.arms, self.spaces, self.config.arms, strict=True)]

    def check_state(self, state: dict[str, Any]) -> None:
        """Refuse the checkpoint of a portfolio with other arms (the default arms changed once)."""
        state = state.get("agent", {}) if isinstance(state, dict) else {}
        want = self._arm_names()
        have = state.get("arm_names")  # None: a checkpoint of before they were recorded; its attackers only
        arms = state.get("arms") if isinstance(state.get("arms"), list) else []
        agents = [s.get("name") if isinstance(s, dict) else None for s in arms]
        if (have is not None and have != want) or agents != [a.name for a in self.arms]:
            started = ", ".join(have) if have is not None else ", ".join(str(a) for a in agents)
            raise OlderCheckpointError(
                f"the checkpoint's portfolio arms ({started}) are not those this version builds from the run's "
                f"scenario ({', '.join(want)}): the run was started with other arms (the default arms differ between "
                "versions), so this version cannot resume it; start it again, or resume it with the version "
                "that started it")

    def _load(self, state: dict[str, Any]) -> None:
        self.check_state({"agent": state})
        self.episodes = [int(n) for n in state["episodes"]]
        self.current = int(state["current"])
        for i, (arm, s) in enumerate(zip(self.arms, state["arms"], strict=True)):
            inner = dict(s["agent"])
            for key in arm.append_only:
                inner[key] = state[f"arm{i}.{key}"]
            arm.load_state_dict({**s, "agent": inner})
        if "corners_next" in state:
            self.corners_next = [None if b is None else bool(b) for b in state["corners_next"]]
        cover = state.get("cover")
        if cover is not None:
            self.flat_next = [bool(b) for b in cover["flat_next"]]
            self.last_size = [int(n) for n in cover["last_size"]]
            self._cover_args = [None if c is None else (c[0], c[1], int(seed))
                                for c, seed in zip(self._cover_args, cover["seeds"], strict=True)]
            self.covers = [None if c is None else self._cover(i, *c, drawn=int(n))
                           for i, (c, n) in enumerate(zip(self._cover_args, cover["drawn"], strict=True))]
            for i, c in enumerate(self.covers):
                if isinstance(c, NoveltyCover):
                    c.rng.bit_generator.state = cover["rng"][str(i)]
                    c.rows = [[float(x) for x in row] for row in state[f"arm{i}.novelty"]]
