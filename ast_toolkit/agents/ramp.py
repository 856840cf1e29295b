"""RAMP, "Run Away From Your Past", on SAC, and the unified attack + exploration - imitation reward.

Source: Le Tolguenec et al., "Exploration by Running Away from the Past" (manuscript; the
defaults from the authors' published code: beta = 1/32, logit clamp 5, classifier MLP 256-256,
learning rate 1e-4, batch 256). The attackers are :class:`~ast_toolkit.agents.sac.SAC` with another
reward of a minibatch (s, a, r_attack, s'):

    r = r_attack + lambda_exp * r_exp(s') - lambda_imit * r_imit(s')

* **The past** is a geometric mixture of the occupancies of the past policies,
  mu_{n+1} = beta rho_{n+1} + (1 - beta) mu_n (:class:`MixtureBuffer`): after each generation every
  slot of a fixed-size buffer is replaced, with probability beta, by a state drawn from the
  generation's states, so a state k generations old survives with probability (1 - beta)^k.
* **RAMP-KL** (``ramp_kl``): a classifier D tells the current policy's states (the last
  generation's, label 1) from the mixture (label 0); at the optimum its logit is
  log rho / (beta rho + (1 - beta) mu), the integrand of KL(rho || beta rho + (1 - beta) mu), and
  r_exp(s) is that logit, clamped to +-``logit_clamp``.
* **RAMP-W** (``ramp_w``): a potential f maximises E_rho f - E_mu f under |f(s) - f(s')| <= 1 on
  the transitions (the temporal metric: one frame is distance 1), the constraint by a penalty
  whose multiplier follows dual ascent; r_exp(s) = f(s) - E_mu f, the state's share of the
  Wasserstein estimate (the difference of potentials between the state and the past).
* **What the classifiers see** (``explore_on``): the observation (``"observation"``, the paper's
  choice), or the lanes' view of the mechanisms (``"mechanism"``, :data:`MECHANISM_FEATURES`):
  the height, the vertical speed and weight on the main wheels (where the landing is), and the
  lanes' differences of mode, integrator and order with the monitor's count (how far apart the
  lanes are). On the observation, the classifiers tell states apart by whatever separates them
  most, the time and the airspeed included; on the mechanism view only by where the aircraft is
  and how the lanes part. The mixture, the recent and the nominal states are held in that view.
* **Imitation**: r_imit is the clamped logit of a second classifier, the adversary's recent states
  (label 1) against the states of nominal, operator-flown episodes (label 0): high where the
  adversary goes and the operator never does. The nominal episodes are the ``constant_action``
  policy ``NOMINAL`` (no input, no delay), asked once, in the first generation, beside the actor
  (only when lambda_imit > 0; their transitions also enter the replay buffer).

With lambda_exp = lambda_imit = 0 the SAC updates are exactly those of ``sac`` (the classifiers
draw from generators of their own). Every term is logged: ``ramp/r_attack``, ``ramp/r_exp``,
``ramp/r_imit``, ``ramp/reward`` (batch means), and the classifiers' losses.

Invalid episodes (``Result.valid`` False) never enter the replay buffer or the classifier's
state sets (own and nominal); their penalty fitness counts only in the metrics.
"""

from __future__ import annotations

from typing import Any, ClassVar, Literal

import numpy as np
import torch
import torch.nn.functional as F
from pydantic import Field
from torch import nn

import ast_toolkit.seeds as seeds
from ast_toolkit.agents.base import Candidate, Result, register
from ast_toolkit.agents.sac import SAC, Batch, SACAgentConfig
from ast_toolkit.agents.torch_codec import (
    adam_state,
    array_state,
    load_adam_state,
    load_array,
    load_module_state,
    module_state,
)
from ast_toolkit.contract import OBS_DIM, OBSERVATION
from ast_toolkit.policies import NOMINAL

_OBS = {name: i for i, (name, _) in enumerate(OBSERVATION)}
#: The ``"mechanism"`` view of an observation: (name, entry, entry subtracted or None); each
#: feature is the observation's entry (value / scale), or the COM entry less the MON entry
#: (both lanes' entries share a scale).
MECHANISM_FEATURES: tuple[tuple[str, str, str | None], ...] = (
    ("h_agl", "h_agl_ft", None),
    ("hdot", "hdot_fps", None),
    ("main_wow", "main_wow", None),
    ("mode_difference", "com_mode", "mon_mode"),
    ("integrator_difference", "com_integrator_deg", "mon_integrator_deg"),
    ("order_difference", "com_order_deg", "mon_order_deg"),
    ("monitor_count", "monitor_count", None),
)


def mechanism_view(obs: np.ndarray) -> np.ndarray:
    """The ``"mechanism"`` features (N, len(MECHANISM_FEATURES)) of observations (N, OBS_DIM), float32."""
    obs = np.asarray(obs, np.float32)
    cols = [obs[:, _OBS[a]] if b is None else obs[:, _OBS[a]] - obs[:, _OBS[b]] for _, a, b in MECHANISM_FEATURES]
    return np.stack(cols, axis=1)


class StateSet:
    """A fixed-capacity set of states, float32, with JSON state (base64)."""

    def __init__(self, capacity: int, obs_dim: int = OBS_DIM):
        self.capacity = capacity
        self.states = np.zeros((capacity, obs_dim), np.float32)
        self.size = 0

    def replace_all(self, states: np.ndarray, rng: np.random.Generator) -> None:
        """Hold ``states`` (N, obs_dim): all of them, or ``capacity`` drawn without replacement."""
        if len(states) > self.capacity:
            states = states[np.sort(rng.choice(len(states), self.capacity, replace=False))]
        self.size = len(states)
        self.states[: self.size] = states

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """n states drawn uniformly with replacement, (n, obs_dim)."""
        return self.states[rng.integers(0, self.size, size=n)]

    def state(self) -> dict[str, Any]:
        return {"size": self.size, "states": array_state(self.states[: self.size])}

    def load(self, state: dict[str, Any]) -> None:
        self.size = int(state["size"])
        self.states[: self.size] = load_array(state["states"]).reshape(self.size, self.states.shape[1])


class MixtureBuffer(StateSet):
    """The geometric mixture mu of past occupancies (see the module docstring).

    Args:
        capacity: states held.
        beta: the weight of the present, in (0, 1].
    """

    def __init__(self, capacity: int, beta: float, obs_dim: int = OBS_DIM):
        super().__init__(capacity, obs_dim)
        self.beta = beta

    def update(self, states: np.ndarray, rng: np.random.Generator) -> int:
        """mu <- beta rho + (1 - beta) mu, rho the empirical distribution of ``states`` (N, obs_dim).

        The first call fills the buffer from ``states`` (mu_1 = rho_1); later each slot is replaced
        with probability beta by a state drawn uniformly from ``states``. Returns the slots written.
        """
        if len(states) == 0:
            return 0
        if self.size == 0:
            self.size = self.capacity
            self.states[:] = states[rng.integers(0, len(states), size=self.capacity)]
            return self.capacity
        slots = np.flatnonzero(rng.random(self.size) < self.beta)
        self.states[slots] = states[rng.integers(0, len(states), size=len(slots))]
        return len(slots)


def mlp(obs_dim: int, hidden: int) -> nn.Sequential:
    """s (N, obs_dim) -> (N, 1), two ReLU layers."""
    return nn.Sequential(nn.Linear(obs_dim, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(),
                         nn.Linear(hidden, 1))


class LogitClassifier:
    """D(s): label 1 (the positives) against label 0 (the negatives), binary cross-entropy, Adam.

    Its reward is the logit clamped to +-``clamp``: at the optimum, log p_pos(s) / p_neg(s).
    """

    def __init__(self, obs_dim: int, hidden: int, lr: float, clamp: float, seed: int):
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            self.net = mlp(obs_dim, hidden)
        self.opt = torch.optim.Adam(self.net.parameters(), lr=lr)
        self.clamp = clamp
        self.trained = False

    def train_step(self, pos: np.ndarray, neg: np.ndarray) -> float:
        """One step on positives (N, obs_dim) and negatives (M, obs_dim); the loss."""
        logits = self.net(torch.as_tensor(np.concatenate([pos, neg]), dtype=torch.float32))[:, 0]
        labels = torch.cat([torch.ones(len(pos)), torch.zeros(len(neg))])
        loss = F.binary_cross_entropy_with_logits(logits, labels)
        self.opt.zero_grad()
        loss.backward()
        self.opt.step()
        self.trained = True
        return loss.item()

    def reward(self, states: np.ndarray) -> np.ndarray:
        """Clamped logits (N,) of states (N, obs_dim); zeros before any training."""
        if not self.trained:
            return np.zeros(len(states), np.float32)
        with torch.no_grad():
            logit = self.net(torch.as_tensor(states, dtype=torch.float32))[:, 0]
        return logit.clamp(-self.clamp, self.clamp).numpy()

    def state(self) -> dict[str, Any]:
        return {"net": module_state(self.net), "adam": adam_state(self.opt), "trained": self.trained}

    def load(self, state: dict[str, Any]) -> None:
        load_module_state(self.net, state["net"])
        load_adam_state(self.opt, state["adam"])
        self.trained = bool(state["trained"])


class LipschitzPotential:
    """f(s) maximising E_pos f - E_neg f subject to |f(s) - f(s')| <= 1 on transitions (s, s').

    Loss: -E_pos f + E_neg f + lam * E max(|f(s) - f(s')| - 1, -slack); after each step the multiplier
    lam <- max(0, lam + multiplier_lr * E max(|f(s) - f(s')| - 1, -slack)) (dual ascent).
    """

    def __init__(self, obs_dim: int, hidden: int, lr: float, slack: float, multiplier: float,
                 multiplier_lr: float, seed: int):
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            self.net = mlp(obs_dim, hidden)
        self.opt = torch.optim.Adam(self.net.parameters(), lr=lr)
        self.slack, self.multiplier, self.multiplier_lr = slack, multiplier, multiplier_lr
        self.offset = 0.0  # E_neg f after the last training (the reward's zero)
        self.trained = False

    def train_step(self, pos: np.ndarray, neg: np.ndarray, s: np.ndarray, s2: np.ndarray) -> tuple[float, float]:
        """One step; the Wasserstein estimate E_pos f - E_neg f and the constraint's mean."""
        f = lambda x: self.net(torch.as_tensor(x, dtype=torch.float32))[:, 0]  # noqa: E731
        w = f(pos).mean() - f(neg).mean()
        violation = torch.clamp((f(s) - f(s2)).abs() - 1.0, min=-self.slack).mean()
        loss = -w + self.multiplier * violation
        self.opt.zero_grad()
        loss.backward()
        self.opt.step()
        self.multiplier = max(0.0, self.multiplier + self.multiplier_lr * violation.item())
        self.trained = True
        return w.item(), violation.item()

    def set_offset(self, neg: np.ndarray) -> None:
        """The reward's zero: E f over ``neg`` (N, obs_dim), states of the past."""
        with torch.no_grad():
            self.offset = float(self.net(torch.as_tensor(neg, dtype=torch.float32)).mean())

    def potential(self, states: np.ndarray) -> np.ndarray:
        """f (N,) of states (N, obs_dim)."""
        with torch.no_grad():
            return self.net(torch.as_tensor(states, dtype=torch.float32))[:, 0].numpy()

    def reward(self, states: np.ndarray) -> np.ndarray:
        """f(s) - E_mu f, (N,); zeros before any training."""
        if not self.trained:
            return np.zeros(len(states), np.float32)
        return (self.potential(states) - self.offset).astype(np.float32)

    def state(self) -> dict[str, Any]:
        return {"net": module_state(self.net), "adam": adam_state(self.opt), "trained": self.trained,
                "multiplier": self.multiplier, "offset": self.offset}

    def load(self, state: dict[str, Any]) -> None:
        load_module_state(self.net, state["net"])
        load_adam_state(self.opt, state["adam"])
        self.trained = bool(state["trained"])
        self.multiplier, self.offset = float(state["multiplier"]), float(state["offset"])


class RampConfig(SACAgentConfig):
    lambda_exp: float = Field(1.0, ge=0.0, le=1000.0)
    """weight of the exploration reward r_exp"""
    lambda_imit: float = Field(0.0, ge=0.0, le=1000.0)
    """weight of the imitation penalty r_imit (> 0 asks for nominal episodes in the first generation)"""
    beta: float = Field(1.0 / 32.0, gt=0.0, le=1.0)
    """weight of the present in the mixture mu of past states"""
    mixture_size: int = Field(10_000, ge=1, le=1_000_000)
    """states held in the mixture"""
    recent_size: int = Field(10_000, ge=1, le=1_000_000)
    """the current policy's states kept (the last generation's, subsampled to this many)"""
    logit_clamp: float = Field(5.0, gt=0.0, le=1000.0)
    """the classifiers' rewards are their logits clamped to +-logit_clamp"""
    classifier_hidden: int = Field(256, ge=1, le=2048)
    """units of each of the classifiers' (or the potential's) two hidden layers"""
    classifier_lr: float = Field(1e-4, gt=0.0, le=1.0)
    """Adam learning rate of the classifiers and the potential"""
    classifier_batch: int = Field(256, ge=1, le=65_536)
    """states of each label in a classifier minibatch"""
    classifier_updates: int = Field(50, ge=0, le=100_000)
    """classifier (and potential) steps per generation (CPU: about 2 ms each at the defaults)"""
    nominal_episodes: int = Field(2, ge=1, le=64)
    """nominal episodes asked for the imitation classifier (first generation, lambda_imit > 0)"""
    explore_on: Literal["observation", "mechanism"] = "observation"
    """the states the classifiers (and the potential) see: the observation, or its mechanism view
    (height, vertical speed, weight on wheels, and the lanes' differences of mode, integrator and
    order with the monitor's count; see the module docstring)"""


class _Ramp(SAC):
    """SAC on r = r_attack + lambda_exp r_exp - lambda_imit r_imit; subclasses give the exploration model."""

    Config = RampConfig
    DEGENERATE: ClassVar[dict | None] = None

    def __init__(self, params, space, rng):
        super().__init__(params, space, rng)
        c = self.config
        ss = np.random.SeedSequence([self.seed, seeds.RAMP]).generate_state(3)
        self.ramp_rng = np.random.default_rng(int(ss[0]))
        self.state_dim = len(MECHANISM_FEATURES) if c.explore_on == "mechanism" else OBS_DIM
        self.mixture = MixtureBuffer(c.mixture_size, c.beta, self.state_dim)
        self.recent = StateSet(c.recent_size, self.state_dim)
        self.nominal = StateSet(c.recent_size, self.state_dim)
        self.explorer = self._make_explorer(int(ss[1]))
        self.imitation = LogitClassifier(self.state_dim, c.classifier_hidden, c.classifier_lr, c.logit_clamp,
                                         int(ss[2]))

    def view(self, obs: np.ndarray) -> np.ndarray:
        """What the classifiers see of observations (N, OBS_DIM): themselves, or their mechanism view."""
        return mechanism_view(obs) if self.config.explore_on == "mechanism" else obs

    def _make_explorer(self, seed: int) -> LogitClassifier | LipschitzPotential:
        raise NotImplementedError

    def _train_explorer(self) -> dict[str, float]:
        raise NotImplementedError

    @staticmethod
    def _is_nominal(cand: Candidate) -> bool:
        return "policy" in cand.extra

    def _ask(self) -> list[Candidate]:
        cands = super()._ask()
        if self.config.lambda_imit > 0.0 and self.nominal.size == 0:
            cands += [Candidate(cands[0].theta.copy(), {"policy": NOMINAL.spec()})
                      for _ in range(self.config.nominal_episodes)]
        return cands

    def _before_updates(self, asked: list[Candidate], results: list[Result]) -> dict[str, float]:
        c = self.config
        own = [r.observations for a, r in zip(asked, results, strict=True)
               if not self._is_nominal(a) and r.valid and r.observations is not None and len(r.observations)]
        nominal = [r.observations for a, r in zip(asked, results, strict=True)
                   if self._is_nominal(a) and r.valid and r.observations is not None and len(r.observations)]
        if nominal:
            self.nominal.replace_all(self.view(np.concatenate(nominal).astype(np.float32)), self.ramp_rng)
        metrics: dict[str, float] = {}
        if not own:
            return metrics
        states = self.view(np.concatenate(own).astype(np.float32))
        metrics["ramp/mixture_replaced"] = float(self.mixture.update(states, self.ramp_rng))
        self.recent.replace_all(states, self.ramp_rng)
        if c.classifier_updates and self.buffer.size:
            metrics.update(self._train_explorer())
            if self.nominal.size and c.lambda_imit > 0.0:
                losses = [self.imitation.train_step(self.recent.sample(c.classifier_batch, self.ramp_rng),
                                                    self.nominal.sample(c.classifier_batch, self.ramp_rng))
                          for _ in range(c.classifier_updates)]
                metrics["ramp/imit_loss"] = float(np.mean(losses))
        return metrics

    def _reward(self, batch: Batch) -> tuple[np.ndarray, dict[str, float]]:
        c = self.config
        r_attack = batch.rewards
        seen = self.view(batch.next_obs)
        r_exp = self.explorer.reward(seen)
        r_imit = self.imitation.reward(seen)
        r = r_attack + c.lambda_exp * r_exp - c.lambda_imit * r_imit
        return r.astype(np.float32), {"ramp/r_attack": float(r_attack.mean()), "ramp/r_exp": float(r_exp.mean()),
                                      "ramp/r_imit": float(r_imit.mean()), "ramp/reward": float(r.mean())}

    def _state(self) -> dict[str, Any]:
        return {**super()._state(), "ramp_rng": self.ramp_rng.bit_generator.state, "mixture": self.mixture.state(),
                "recent": self.recent.state(), "nominal": self.nominal.state(), "explorer": self.explorer.state(),
                "imitation": self.imitation.state()}

    def _load(self, state: dict[str, Any]) -> None:
        super()._load(state)
        self.ramp_rng.bit_generator.state = state["ramp_rng"]
        for k in ("mixture", "recent", "nominal", "explorer", "imitation"):
            getattr(self, k).load(state[k])


@register
class RampKL(_Ramp):
    """RAMP-KL: r_exp is the clamped logit of the classifier recent states (1) vs the mixture (0)."""

    name = "ramp_kl"

    def _make_explorer(self, seed: int) -> LogitClassifier:
        c = self.config
        return LogitClassifier(self.state_dim, c.classifier_hidden, c.classifier_lr, c.logit_clamp, seed)

    def _train_explorer(self) -> dict[str, float]:
        c = self.config
        losses = [self.explorer.train_step(self.recent.sample(c.classifier_batch, self.ramp_rng),
                                           self.mixture.sample(c.classifier_batch, self.ramp_rng))
                  for _ in range(c.classifier_updates)]
        return {"ramp/exp_loss": float(np.mean(losses))}


class RampWConfig(RampConfig):
    lipschitz_slack: float = Field(0.01, ge=0.0, le=10.0)
    """epsilon of the penalty max(|f(s) - f(s')| - 1, -epsilon): how far below 1 still earns credit"""
    multiplier: float = Field(1.0, ge=0.0, le=1000.0)
    """initial Lagrange multiplier of the Lipschitz constraint"""
    multiplier_lr: float = Field(0.1, ge=0.0, le=100.0)
    """dual-ascent step of the multiplier"""


@register
class RampW(_Ramp):
    """RAMP-W: r_exp = f(s) - E_mu f, f a 1-Lipschitz potential (per frame) between recent states and mu."""

    name = "ramp_w"
    Config = RampWConfig

    def _make_explorer(self, seed: int) -> LipschitzPotential:
        c = self.config
        return LipschitzPotential(self.state_dim, c.classifier_hidden, c.classifier_lr, c.lipschitz_slack, c.multiplier,
                                  c.multiplier_lr, seed)

    def _train_explorer(self) -> dict[str, float]:
        c = self.config
        w, v = [], []
        for _ in range(c.classifier_updates):
            tr = self.buffer.sample(c.classifier_batch, self.ramp_rng)
            wi, vi = self.explorer.train_step(self.recent.sample(c.classifier_batch, self.ramp_rng),
                                              self.mixture.sample(c.classifier_batch, self.ramp_rng),
                                              self.view(tr.obs), self.view(tr.next_obs))
            w.append(wi)
            v.append(vi)
        self.explorer.set_offset(self.mixture.sample(c.classifier_batch, self.ramp_rng))
        return {"ramp/wasserstein": float(np.mean(w)), "ramp/lipschitz_violation": float(np.mean(v)),
                "ramp/multiplier": self.explorer.multiplier}
