"""Soft Actor-Critic, and SAC as an attacker.

Source: Haarnoja et al. (2018), *Soft Actor-Critic: Off-Policy Maximum Entropy Deep Reinforcement
Learning with a Stochastic Actor*, and *Soft Actor-Critic Algorithms and Applications* (the tuned
temperature), written in the CleanRL manner: one file, read top to bottom.

* :class:`SACConfig` -- the learner's hyper-parameters, a docstring under each.
* :class:`Actor` -- a tanh-squashed Gaussian, two hidden layers (ReLU), heads for the mean and the
  log standard deviation (squashed into ``[LOG_STD_MIN, LOG_STD_MAX]``).
* :class:`SoftQNetwork` -- Q(s, a), two hidden layers; the learner holds two and their targets.
* :class:`ReplayBuffer` -- numpy ring buffer of (s, a, r, s', done).
* :class:`SACLearner` -- ``update(batch)``: the twin-Q soft Bellman step, the delayed actor and
  temperature steps, Polyak averaging of the targets.
* :func:`train_gym` -- the learner on a Gymnasium environment (``ast-toolkit bench sac-pendulum``
  checks it on ``Pendulum-v1``).
* :class:`SAC` -- the attacker ``sac``: its candidates are copies of its current stochastic actor
  (the ``gaussian_mlp`` policy of :mod:`ast_toolkit.policies.params`, flown with the episode's
  generator), and it learns from every frame the campaign tells it, reward d (deg).

Checkpoints are JSON: tensors and the replay buffer in the codec of :mod:`ast_toolkit.agents.torch_codec`.
Everything random is drawn from generators the learner owns (a torch generator for the actor's
noise, a numpy generator for the minibatches), so an attacker resumed from its JSON checkpoint
takes exactly the steps an uninterrupted one takes.

Invalid episodes (``Result.valid`` False) never enter the replay buffer; their penalty fitness
(the generation's worst valid fitness) counts only in the metrics.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
import torch
import torch.nn.functional as F
from pydantic import BaseModel, ConfigDict, Field
from torch import nn

import ast_toolkit.seeds as seeds
from ast_toolkit.agents.base import Agent, AgentConfig, AgentError, Candidate, Result, register
from ast_toolkit.agents.torch_codec import (
    adam_state,
    array_state,
    generator_state,
    load_adam_state,
    load_array,
    load_generator_state,
    load_module_state,
    module_state,
)
from ast_toolkit.contract import ACTION_DIM, OBS_DIM
from ast_toolkit.policies.params import LOG_STD_MAX, LOG_STD_MIN, gaussian_mlp_size


class SACConfig(BaseModel):
    """Hyper-parameters of the SAC learner (CleanRL's defaults), written once: the attacker ``sac``
    takes them as its own (:class:`SACAgentConfig`); the actor's width is the learner's argument
    (the attacker's is campaign.hidden)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    gamma: float = Field(0.99, ge=0.0, lt=1.0)
    """discount per step (the attacker's step is a frame: 0.99 at 100 Hz is a horizon of about 1 s)"""
    tau: float = Field(0.005, gt=0.0, le=1.0)
    """target smoothing coefficient (Polyak)"""
    batch_size: int = Field(256, ge=1, le=65_536)
    """minibatch size of an update"""
    policy_lr: float = Field(3e-4, ge=0.0, le=1.0)
    """Adam learning rate of the actor and of the temperature"""
    q_lr: float = Field(1e-3, ge=0.0, le=1.0)
    """Adam learning rate of the twin Q networks"""
    policy_frequency: int = Field(2, ge=1, le=100)
    """the actor and the temperature are updated every policy_frequency updates (that many times, delayed)"""
    target_network_frequency: int = Field(1, ge=1, le=100)
    """the targets are moved towards the Q networks every target_network_frequency updates"""
    alpha: float = Field(0.2, gt=0.0, le=100.0)
    """entropy temperature (its initial value when autotune)"""
    autotune: bool = True
    """tune the temperature towards the target entropy -dim(A) (the attacker's: -2)"""
    critic_hidden: int = Field(256, ge=1, le=1024)
    """units of each of the Q networks' two hidden layers"""


@dataclass
class Batch:
    """A minibatch: obs (N, obs_dim), actions (N, act_dim) in [-1, 1], rewards (N,), next_obs, dones (N,)."""

    obs: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_obs: np.ndarray
    dones: np.ndarray


class Actor(nn.Module):
    """pi(a|s) = tanh(N(mu(s), sigma(s))): the same network as ``GaussianMLPPolicy`` (numpy)."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: int):
        super().__init__()
        self.fc1 = nn.Linear(obs_dim, hidden)
        self.fc2 = nn.Linear(hidden, hidden)
        self.head = nn.Linear(hidden, 2 * act_dim)  # mean, then raw log-std
        self.act_dim = act_dim

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean (N, act_dim) and log standard deviation (N, act_dim) of the pre-squash Gaussian."""
        h = F.relu(self.fc2(F.relu(self.fc1(obs))))
        out = self.head(h)
        mean, raw = out[:, : self.act_dim], out[:, self.act_dim :]
        log_std = LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (torch.tanh(raw) + 1.0)
        return mean, log_std

    def sample(self, obs: torch.Tensor, gen: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        """A reparameterised action (N, act_dim) in (-1, 1) and its log-probability (N, 1)."""
        mean, log_std = self(obs)
        std = log_std.exp()
        eps = torch.randn(mean.shape, generator=gen, dtype=mean.dtype)
        x = mean + std * eps
        action = torch.tanh(x)
        log_prob = (-0.5 * eps**2 - log_std - 0.5 * math.log(2.0 * math.pi)).sum(1, keepdim=True)
        log_prob = log_prob - torch.log(1.0 - action.pow(2) + 1e-6).sum(1, keepdim=True)
        return action, log_prob

    def flat(self) -> np.ndarray:
        """The weights packed as ``GaussianMLPPolicy`` reads them, (n,) float64."""
        parts = [self.fc1.weight, self.fc1.bias, self.fc2.weight, self.fc2.bias, self.head.weight, self.head.bias]
        return np.concatenate([p.detach().double().numpy().ravel() for p in parts])


class SoftQNetwork(nn.Module):
    """Q(s, a): (N, obs_dim), (N, act_dim) -> (N, 1)."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: int):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(obs_dim + act_dim, hidden), nn.ReLU(), nn.Linear(hidden, hidden),
                                 nn.ReLU(), nn.Linear(hidden, 1))

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([obs, action], dim=1))


class ReplayBuffer:
    """A ring buffer of transitions, float32.

    Args:
        capacity: transitions held; the oldest is overwritten first.
        obs_dim, act_dim: sizes of a state and an action.
    """

    def __init__(self, capacity: int, obs_dim: int, act_dim: int):
        self.capacity = capacity
        self.obs = np.zeros((capacity, obs_dim), np.float32)
        self.actions = np.zeros((capacity, act_dim), np.float32)
        self.rewards = np.zeros(capacity, np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), np.float32)
        self.dones = np.zeros(capacity, np.float32)
        self.pos = 0
        self.size = 0

    def add(self, obs: np.ndarray, actions: np.ndarray, rewards: np.ndarray, next_obs: np.ndarray,
            dones: np.ndarray) -> None:
        """Append N transitions: (N, obs_dim), (N, act_dim), (N,), (N, obs_dim), (N,)."""
        for i in range(0, len(obs), self.capacity):  # more than the capacity: only the last ones stay
            chunk = slice(i, i + self.capacity)
            n = len(obs[chunk])
            idx = (self.pos + np.arange(n)) % self.capacity
            self.obs[idx], self.actions[idx], self.rewards[idx] = obs[chunk], actions[chunk], rewards[chunk]
            self.next_obs[idx], self.dones[idx] = next_obs[chunk], dones[chunk]
            self.pos = int((self.pos + n) % self.capacity)
            self.size = min(self.capacity, self.size + n)

    def sample(self, n: int, rng: np.random.Generator) -> Batch:
        """n transitions drawn uniformly with replacement."""
        idx = rng.integers(0, self.size, size=n)
        return Batch(self.obs[idx], self.actions[idx], self.rewards[idx].copy(), self.next_obs[idx],
                     self.dones[idx])

    def state(self) -> dict[str, Any]:
        """JSON data: the filled part, base64 float32 (exact and four times smaller than lists)."""
        return {"capacity": self.capacity, "pos": self.pos, "size": self.size,
                **{k: array_state(getattr(self, k)[: self.size])
                   for k in ("obs", "actions", "rewards", "next_obs", "dones")}}

    def load(self, state: dict[str, Any]) -> None:
        if int(state["capacity"]) != self.capacity:
            raise AgentError(f"checkpoint replay buffer holds {state['capacity']}, the config {self.capacity}")
        self.pos, self.size = int(state["pos"]), int(state["size"])
        for k in ("obs", "actions", "rewards", "next_obs", "dones"):
            arr = getattr(self, k)
            arr[: self.size] = load_array(state[k]).reshape((self.size, *arr.shape[1:]))


class SACLearner:
    """The SAC update on minibatches of transitions.

    Args:
        obs_dim, act_dim: sizes of a state and an action (actions live in [-1, 1]^act_dim).
        config: the hyper-parameters.
        seed: seeds the networks' initial weights and the learner's torch generator.
        actor_hidden: units of each of the actor's two hidden layers.
    """

    def __init__(self, obs_dim: int, act_dim: int, config: SACConfig, seed: int, actor_hidden: int = 256):
        self.config = c = config
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            self.actor = Actor(obs_dim, act_dim, actor_hidden)
            self.qf1 = SoftQNetwork(obs_dim, act_dim, c.critic_hidden)
            self.qf2 = SoftQNetwork(obs_dim, act_dim, c.critic_hidden)
        self.qf1_target = SoftQNetwork(obs_dim, act_dim, c.critic_hidden)
        self.qf2_target = SoftQNetwork(obs_dim, act_dim, c.critic_hidden)
        self.qf1_target.load_state_dict(self.qf1.state_dict())
        self.qf2_target.load_state_dict(self.qf2.state_dict())
        self.q_optimizer = torch.optim.Adam(list(self.qf1.parameters()) + list(self.qf2.parameters()), lr=c.q_lr)
        self.actor_optimizer = torch.optim.Adam(self.actor.parameters(), lr=c.policy_lr)
        self.target_entropy = -float(act_dim)
        self.log_alpha = torch.tensor([math.log(c.alpha)], requires_grad=True)
        self.a_optimizer = torch.optim.Adam([self.log_alpha], lr=c.policy_lr)
        self.gen = torch.Generator().manual_seed(seed + 1)
        self.updates = 0

    @property
    def alpha(self) -> float:
        return float(self.log_alpha.exp().item()) if self.config.autotune else self.config.alpha

    def act(self, obs: np.ndarray) -> np.ndarray:
        """A stochastic action (act_dim,) in (-1, 1) for one observation (obs_dim,)."""
        with torch.no_grad():
            a, _ = self.actor.sample(torch.as_tensor(obs, dtype=torch.float32)[None], self.gen)
        return a[0].numpy().astype(np.float64)

    def update(self, batch: Batch) -> dict[str, float]:
        """One gradient step on ``batch``; returns the losses of this step (namespaced keys)."""
        c = self.config
        obs, actions = torch.as_tensor(batch.obs), torch.as_tensor(batch.actions)
        rewards = torch.as_tensor(batch.rewards, dtype=torch.float32)[:, None]
        next_obs = torch.as_tensor(batch.next_obs)
        dones = torch.as_tensor(batch.dones, dtype=torch.float32)[:, None]
        alpha = self.alpha

        # The soft Bellman target, from the targets and the current actor at s'.
        with torch.no_grad():
            next_a, next_logp = self.actor.sample(next_obs, self.gen)
            q_next = torch.min(self.qf1_target(next_obs, next_a), self.qf2_target(next_obs, next_a))
            target = rewards + (1.0 - dones) * c.gamma * (q_next - alpha * next_logp)
        qf1_loss = F.mse_loss(self.qf1(obs, actions), target)
        qf2_loss = F.mse_loss(self.qf2(obs, actions), target)
        self.q_optimizer.zero_grad()
        (qf1_loss + qf2_loss).backward()
        self.q_optimizer.step()
        out = {"losses/qf1": qf1_loss.item(), "losses/qf2": qf2_loss.item()}

        if self.updates % c.policy_frequency == 0:
            # Delayed (TD3-style): as many actor steps as updates skipped, to keep the ratio 1.
            for _ in range(c.policy_frequency):
                a, logp = self.actor.sample(obs, self.gen)
                q = torch.min(self.qf1(obs, a), self.qf2(obs, a))
                actor_loss = (alpha * logp - q).mean()
                self.actor_optimizer.zero_grad()
                actor_loss.backward()
                self.actor_optimizer.step()
                out["losses/actor"] = actor_loss.item()
                if c.autotune:
                    alpha_loss = (-self.log_alpha.exp() * (logp.detach() + self.target_entropy)).mean()
                    self.a_optimizer.zero_grad()
                    alpha_loss.backward()
                    self.a_optimizer.step()
                    alpha = self.alpha
                    out["losses/alpha"] = alpha_loss.item()

        if self.updates % c.target_network_frequency == 0:
            with torch.no_grad():
                for net, tgt in ((self.qf1, self.qf1_target), (self.qf2, self.qf2_target)):
                    for p, tp in zip(net.parameters(), tgt.parameters(), strict=True):
                        tp.mul_(1.0 - c.tau).add_(c.tau * p)
        self.updates += 1
        return out

    def state(self) -> dict[str, Any]:
        """JSON data: weights, optimisers, temperature, generator, update count."""
        return {
            **{k: module_state(getattr(self, k)) for k in ("actor", "qf1", "qf2", "qf1_target", "qf2_target")},
            **{k: adam_state(getattr(self, k)) for k in ("q_optimizer", "actor_optimizer", "a_optimizer")},
            "log_alpha": float(self.log_alpha.item()),
            "gen": generator_state(self.gen),
            "updates": self.updates,
        }

    def load(self, state: dict[str, Any]) -> None:
        for k in ("actor", "qf1", "qf2", "qf1_target", "qf2_target"):
            load_module_state(getattr(self, k), state[k])
        for k in ("q_optimizer", "actor_optimizer", "a_optimizer"):
            load_adam_state(getattr(self, k), state[k])
        with torch.no_grad():
            self.log_alpha.fill_(float(state["log_alpha"]))
        load_generator_state(self.gen, state["gen"])
        self.updates = int(state["updates"])


# -- SAC on a Gymnasium environment -------------------------------------------------------------


@dataclass
class GymResult:
    """What :func:`train_gym` returns.

    Attributes:
        episode_returns: the return of every training episode, in order.
        eval_returns: the returns of the evaluation episodes (deterministic actor, after training).
        steps: environment steps taken.
    """

    episode_returns: list[float] = field(default_factory=list)
    eval_returns: list[float] = field(default_factory=list)
    steps: int = 0


def train_gym(env_id: str = "Pendulum-v1", total_steps: int = 15_000, seed: int = 0,
              config: SACConfig | None = None, learning_starts: int = 1_000, buffer_size: int = 100_000,
              eval_episodes: int = 10, on_step: Callable[[int], None] | None = None) -> GymResult:
    """Train SAC on a Gymnasium environment with a box action space, then evaluate it.

    One update per environment step after ``learning_starts`` uniformly random steps (CleanRL's
    loop); the evaluation flies the actor's mean action.

    Args:
        env_id: a registered Gymnasium id.
        total_steps: environment steps of training.
        seed: seeds the environment, the action sampling and the learner.
        config: the learner's hyper-parameters (default :class:`SACConfig`).
        learning_starts: random steps before the first update.
        buffer_size: replay capacity, transitions.
        eval_episodes: evaluation episodes after training (seeds ``seed + 10_000 + i``).
        on_step: called with the step count after each step (progress bars).
    """
    import gymnasium as gym

    config = config or SACConfig()
    env = gym.wrappers.RecordEpisodeStatistics(gym.make(env_id))
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    low, high = env.action_space.low.astype(np.float64), env.action_space.high.astype(np.float64)
    scale, bias = (high - low) / 2.0, (high + low) / 2.0
    learner = SACLearner(obs_dim, act_dim, config, seed)
    buffer = ReplayBuffer(buffer_size, obs_dim, act_dim)
    rng = np.random.default_rng(seed)
    out = GymResult()
    obs, _ = env.reset(seed=seed)
    for step in range(total_steps):
        a = rng.uniform(-1.0, 1.0, act_dim) if step < learning_starts else learner.act(obs)
        next_obs, reward, terminated, truncated, info = env.step(a * scale + bias)
        buffer.add(obs[None], a[None], np.array([reward]), next_obs[None], np.array([float(terminated)]))
        obs = next_obs
        if terminated or truncated:
            out.episode_returns.append(float(info["episode"]["r"]))
            obs, _ = env.reset()
        if step >= learning_starts:
            learner.update(buffer.sample(config.batch_size, rng))
        if on_step is not None:
            on_step(step + 1)
    out.steps = total_steps
    for i in range(eval_episodes):
        obs, _ = env.reset(seed=seed + 10_000 + i)
        done, ret = False, 0.0
        while not done:
            with torch.no_grad():
                mean, _ = learner.actor(torch.as_tensor(obs, dtype=torch.float32)[None])
            obs, reward, terminated, truncated, _ = env.step(torch.tanh(mean)[0].numpy() * scale + bias)
            ret += float(reward)
            done = terminated or truncated
        out.eval_returns.append(ret)
    env.close()
    return out


# -- SAC as an attacker -------------------------------------------------------------------------


class _Generations(AgentConfig):
    episodes_per_generation: int = Field(2, ge=1, le=256)
    """copies of the current actor flown per generation (each its own episode seed)"""


class SACAgentConfig(SACConfig, _Generations):
    """The attacker's hyper-parameters: episodes_per_generation, the learner's (:class:`SACConfig`,
    the actor's width is campaign.hidden), then the loop's."""

    buffer_size: int = Field(50_000, ge=1, le=1_000_000)
    """replay capacity, transitions (kept in the JSON checkpoint, base64 float32)"""
    frame_stride: int = Field(1, ge=1, le=1000)
    """one transition every frame_stride frames enters the replay buffer (s' is the next frame)"""
    updates_per_step: float = Field(1.0, ge=0.0, le=100.0)
    """gradient updates per transition stored"""
    max_updates_per_generation: int = Field(500, ge=0, le=1_000_000)
    """cap on a generation's updates, so that a generation stays affordable on a CPU"""
    learning_starts: int = Field(1_000, ge=0, le=10_000_000)
    """transitions stored before the first update"""
    trip_terminal: bool = True
    """a monitor trip is a terminal state to the learner (done = 1: nothing after it). False: the
    trip's last frame bootstraps from its own state (done = 0, s' = s), as if the episode flew on
    in the state that tripped. With the per-frame reward d and the episode ending at the trip, a
    terminal trip is worth a few frames of d while not tripping is worth d over the whole approach,
    so the learner is taught to stay just below the threshold; bootstrapped, the trip is worth about
    d / (1 - gamma), as if its d went on"""


def episode_transitions(result: Result, stride: int, trip_terminal: bool = True) -> tuple[np.ndarray, ...] | None:
    """(s, a, r, s', done) of one told episode, every ``stride`` frames, or None without transitions.

    Frame t gives (obs[t], actions[t], rewards[t], obs[t + 1], 0). The last frame enters only when
    the episode ended in a terminal state (done = 1, s' = its own state, unused by the target); on
    the time limit there is no next state to learn from. With ``trip_terminal`` False, the last
    frame of an episode that ended at a monitor trip enters with done = 0 (s' its own state, from
    which the target bootstraps).
    """
    if not result.valid or result.observations is None or result.actions is None or result.rewards is None:
        return None  # an invalid episode never enters the replay buffer
    obs, act, rew = result.observations, result.actions, result.rewards
    n = len(obs)
    if n == 0:
        return None
    nxt = np.concatenate([obs[1:], obs[-1:]])
    done = np.zeros(n)
    done[-1] = 0.0 if (not trip_terminal and result.end_reason == "trip") else 1.0
    idx = np.arange(0, n - 1, stride)
    if result.terminated:
        idx = np.append(idx, n - 1)
    if idx.size == 0:
        return None
    return (obs[idx].astype(np.float32), act[idx].astype(np.float32), rew[idx].astype(np.float32),
            nxt[idx].astype(np.float32), done[idx].astype(np.float32))


@register
class SAC(Agent):
    """The attacker ``sac``: SAC on the per-frame reward d (deg), its actor as the candidate.

    Each generation asks for ``episodes_per_generation`` copies of the current actor (theta: its
    weights, the ``gaussian_mlp`` parameterisation; the episode seed gives each its own noise),
    stores the told transitions and takes ``min(updates_per_step * stored, max_updates_per_generation)``
    updates. Subclasses change the reward of a minibatch with :meth:`_reward`.
    """

    name = "sac"
    Config = SACAgentConfig
    default_policy = "gaussian_mlp"
    DEGENERATE: ClassVar[dict | None] = None  # a learner has no zero step size that asks for "the mean"

    def __init__(self, params, space, rng):
        super().__init__(params, space, rng)
        if space.name != "gaussian_mlp":
            raise AgentError(f"attacker {self.name!r} flies its own actor (the gaussian_mlp policy), not "
                             f"{space.name!r}: leave campaign.policy unset (campaign.hidden sets the actor's width)")
        # One intra-op thread: the learner runs beside the rollout workers (one per core), where
        # more threads only wait on each other, and a float result must not depend on how many
        # cores the machine that trains (or resumes) the attacker has.
        torch.set_num_threads(1)
        c = self.config
        self.seed = seed = int(self.rng.integers(2**31 - 1))
        obs_dim = self._learner_obs_dim()
        self.learner = SACLearner(obs_dim, ACTION_DIM, c, seed, actor_hidden=space.hidden)  # c is a SACConfig
        self.buffer = ReplayBuffer(c.buffer_size, obs_dim, ACTION_DIM)
        self.sample_rng = np.random.default_rng(np.random.SeedSequence([seed, seeds.SAC_SAMPLING]))
        self.stored = 0
        if gaussian_mlp_size(space.hidden) != space.dim:
            raise AgentError(f"{self.name}: parameterisation of dim {space.dim} is not a 2x{space.hidden} actor")

    @property
    def wants_transitions(self) -> bool:
        return True

    def _learner_obs_dim(self) -> int:
        """Size of what the actor and the critics see: the observation (LEADS appends its skill)."""
        return OBS_DIM

    def actor_theta(self) -> np.ndarray:
        """The current actor's weights, (space.dim,) float64."""
        return self.learner.actor.flat()

    def _ask(self) -> list[Candidate]:
        theta = self.actor_theta()
        return [Candidate(theta.copy()) for _ in range(self.config.episodes_per_generation)]

    def _store(self, asked: list[Candidate], results: list[Result]) -> int:
        """Store the transitions of the told episodes; the number stored."""
        n = 0
        for r in results:
            tr = episode_transitions(r, self.config.frame_stride, self.config.trip_terminal)
            if tr is not None:
                self.buffer.add(*tr)
                n += len(tr[0])
        return n

    def _reward(self, batch: Batch) -> tuple[np.ndarray, dict[str, float]]:
        """The reward (N,) the learner sees for ``batch``, and its terms' batch means (metrics)."""
        return batch.rewards, {}

    def _before_updates(self, asked: list[Candidate], results: list[Result]) -> dict[str, float]:
        """Hook: what a subclass learns from a generation before the SAC updates (metrics)."""
        return {}

    def _tell(self, asked: list[Candidate], results: list[Result], fitness: np.ndarray) -> dict[str, float]:
        c = self.config
        new = self._store(asked, results)
        self.stored += new
        metrics = self._before_updates(asked, results)
        n_updates = 0
        if self.stored >= c.learning_starts and self.buffer.size > 0:
            n_updates = min(int(round(c.updates_per_step * new)), c.max_updates_per_generation)
        sums: dict[str, float] = {}
        counts: dict[str, int] = {}
        for _ in range(n_updates):
            batch = self.buffer.sample(c.batch_size, self.sample_rng)
            batch.rewards, terms = self._reward(batch)
            for k, v in {**self.learner.update(batch), **terms}.items():
                sums[k] = sums.get(k, 0.0) + v
                counts[k] = counts.get(k, 0) + 1
        metrics.update({k: v / counts[k] for k, v in sums.items()})
        metrics.update({"charts/updates": float(n_updates), "charts/transitions": float(new),
                        "charts/buffer": float(self.buffer.size), "charts/alpha": self.learner.alpha})
        return metrics

    def _state(self) -> dict[str, Any]:
        return {"learner": self.learner.state(), "buffer": self.buffer.state(),
                "sample_rng": self.sample_rng.bit_generator.state, "stored": self.stored}

    def _load(self, state: dict[str, Any]) -> None:
        self.learner.load(state["learner"])
        self.buffer.load(state["buffer"])
        self.sample_rng.bit_generator.state = state["sample_rng"]
        self.stored = int(state["stored"])
