"""LEADS, "Learning Diverse Skills through Successor States", on SAC: a set of different attacks.

Source: Le Tolguenec et al., "Exploration by Learning Diverse Skills through Successor State
Measures", NeurIPS 2024 (its appendix on successor states: the forward-Bellman
operator and the squared-norm loss, after Blier et al. 2021). A certification engineer wants not
one failure but several different ones: LEADS learns one policy pi(a | s, z) for K skills z whose
state distributions differ, each a distinct way to attack the lanes. Read top to bottom:

* **The skills.** The learner is this project's SAC (:mod:`ast_toolkit.agents.sac`) on the
  augmented observation [s, onehot(z)]: actor pi(a | s, z), twin critics Q(s, a, z). Skill z's
  candidate is that actor with the one-hot folded into the first layer's bias (exactly the same
  function), a plain ``gaussian_mlp`` of the campaign's size, labelled ``group = "skill-z"``: the
  campaign keeps and traces each skill's best episode.
* **The successor representation** m(s1, a, s2, z) ~ p(s2 | s1, a, pi, z) / p(s2), the discounted
  occupancy of s2 starting from (s1, a) under skill z over the marginal p of the stored states
  (the paper's "linear parameterisation" m = f rho, here f = m). One SR step is ``sr_step_frames``
  frames: an episode is thousands of 10 ms frames, and 1 s steps with sr_gamma = 0.95 let the SR
  of the start state reach a good part of the approach. It is the fixed point of the
  forward-Bellman operator
  T m(. | s, a) = (1 - gamma) P(. | s, a) + gamma E_{s' ~ P(.|s,a), a' ~ pi(.|s', z)} m(. | s', a'),
  tabular M = (1 - gamma) sum_t gamma^t (P^pi)^{t+1}, and is learnt by minimising
  1/2 ||m - T m_bar||^2_rho (m_bar: a Polyak target), whose sampled form is
  (:func:`successor_td_loss`)::

      L = E[ 1/2 m(s1, a1, s2)^2 - gamma (1 - done) m(s1, a1, s2) m_bar(s', a', s2) ] - (1 - gamma) E[ m(s1, a1, s') ]

  with (s1, a1, s') a stored SR transition, a' ~ pi(. | s', z) and s2 drawn from the buffer's
  states independently. Each skill's SR learns from the transitions that skill flew (an SR step
  spans sr_step_frames frames of the flying skill's actions, so another skill's SR cannot learn
  from it). The network (:class:`SuccessorNet`) is m_z = softplus(phi(s1, a)_z . psi(s2)), every
  skill at once; the TD step is generic over the model (:class:`SuccessorLearner`), so the tests
  check it against the closed form on a tabular chain.
* **The objective.** The talk's lower bound on the mutual information I(S, Z), in the form of the
  LEADS objective G with s2 the skill's target state s_z (its "delta(s | z)"), per transition::

      r_mi(s, a, z) = log( m(s, a, s_z, z) / (1 + sum_z' m(s, a, s_z, z')) )

  plus the **novelty** of the reached state s' (the paper's eq. 1, :meth:`Leads.novelty`)::

      u_t(s, z) = log( m_t(s0, s, z) / sum_{k<t} sum_z' m_k(s0, s, z') )                 explore under-visited areas
                + sum_{z' != z} log( m_t(s_z^{t-1}, s, z) / m_t(s_z'^{t-1}, s, z') )      repulsion between skills
                + sum_{z' != z} log( m_t(s0, s, z) / m_t(s0, s, z') )

  (z' is free in the paper's last term; read it inside the sum). s0 is the start state (the first
  observation of the generation's episodes), m(s1, ., s, z) takes the skill's mean action at s1,
  m_k is the SR of generation k (the last ``novelty_history`` of them are kept; the paper sums over
  all earlier epochs), and s_z^t = argmax of u_t(., z) over the states skill z visited in
  generation t is its target. The SAC updates see
  r = r_attack + lambda_leads * clip(r_mi + u_t(s', z), +-leads_clamp), r_attack = d (deg).
  In r_mi the other skills' SRs are read at skill z's states, where they have no data of their
  own (the paper learns them off-policy, from one-step transitions).
* **Symmetry breaking.** Every LEADS term compares the skills; skills that start as the same
  policy give them nothing to compare. The actor's first-layer weights on the skill inputs start
  ``skill_init_scale`` times larger than torch's default, so the skills start apart, and the
  LEADS reward keeps them apart against the attack reward, which pulls every skill to the same
  attack (measured in ``tests/test_leads.py``: with lambda_leads = 0 the skills of a short
  training are no longer told apart).

Each generation: fly ``episodes_per_generation`` episodes of every skill; store the frames (SAC
buffer) and the SR transitions; train the SR (``sr_updates`` steps); score the skills' states by
u_t and pick the targets; take the SAC updates on the reward above. Every term is logged
(``leads/r_attack``, ``leads/r_mi``, ``leads/u_explore``, ``leads/u_repulsion``, ``leads/u_skills``,
``leads/novelty``, ``leads/r_leads``, ``leads/reward``, batch means) with the SR loss, the MI bound
on the generation's own states (``leads/mi_bound``) and each skill's mean fitness.

Invalid episodes (``Result.valid`` False) never enter the replay buffer, the successor-state
training sets or the start-state mean; their penalty fitness counts only in the metrics.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import torch
import torch.nn.functional as F
from pydantic import Field
from torch import nn

import ast_toolkit.seeds as seeds
from ast_toolkit.agents.base import Candidate, Result, register
from ast_toolkit.agents.sac import (
    SAC,
    Actor,
    Batch,
    ReplayBuffer,
    SACAgentConfig,
    episode_transitions,
)
from ast_toolkit.agents.torch_codec import (
    adam_state,
    generator_state,
    load_adam_state,
    load_generator_state,
    load_module_state,
    load_tensor,
    module_state,
    tensor_state,
)
from ast_toolkit.contract import ACTION_DIM, OBS_DIM

#: m below this is read as this in the logarithms (the SR is a ratio of densities, >= 0).
RATIO_FLOOR = 1e-4


def fold_skill(actor: Actor, skill: int, obs_dim: int = OBS_DIM) -> np.ndarray:
    """The weights (``gaussian_mlp`` layout, float64) of ``actor`` with its skill input fixed to ``skill``.

    The actor reads [s (obs_dim,), onehot(z) (K,)]; W1 [s, onehot(z)] + b1 = W1_s s + (b1 + W1[:, obs_dim + z]),
    so skill z is the plain Gaussian MLP on s whose first bias is b1 + W1[:, obs_dim + z].
    """
    w1 = actor.fc1.weight.detach().double().numpy()
    b1 = actor.fc1.bias.detach().double().numpy() + w1[:, obs_dim + skill]
    rest = [actor.fc2.weight, actor.fc2.bias, actor.head.weight, actor.head.bias]
    return np.concatenate([w1[:, :obs_dim].ravel(), b1] + [p.detach().double().numpy().ravel() for p in rest])


def with_skill(obs: np.ndarray, skills: np.ndarray | int, n_skills: int) -> np.ndarray:
    """[obs, onehot(skill)]: (N, obs_dim) and (N,) or one skill -> (N, obs_dim + n_skills) float32."""
    obs = np.asarray(obs, dtype=np.float32)
    onehot = np.zeros((len(obs), n_skills), np.float32)
    onehot[np.arange(len(obs)), np.broadcast_to(np.asarray(skills), (len(obs),))] = 1.0
    return np.concatenate([obs, onehot], axis=1)


def successor_transitions(result: Result, step: int, stride: int) -> tuple[np.ndarray, ...] | None:
    """SR transitions (s_t, a_t, s_{t+step}, done) of a told episode, every ``stride`` frames.

    When the episode ended in a terminal state before t + step, s' is that state and done = 1; on
    the time limit such frames are dropped (there is no state to learn from). None without
    transitions.
    """
    if not result.valid or result.observations is None or result.actions is None or len(result.observations) < 2:
        return None  # an invalid episode never enters the replay buffer
    obs, act = result.observations, result.actions
    n = len(obs)
    t = np.arange(0, n - 1, stride)
    reached = t + step < n - 1
    keep = reached | result.terminated
    t = t[keep]
    if t.size == 0:
        return None
    nxt = np.minimum(t + step, n - 1)
    done = (~reached[keep]).astype(np.float32) if result.terminated else np.zeros(t.size, np.float32)
    return obs[t].astype(np.float32), act[t].astype(np.float32), obs[nxt].astype(np.float32), done


# -- the successor representation -----------------------------------------------------------------


class SuccessorNet(nn.Module):
    """m(s1, a, s2, z) = softplus(phi(s1, a)_z . psi(s2)) for every skill z at once.

    phi: (N, obs_dim + act_dim) -> (N, K, features) and psi: (N, obs_dim) -> (N, features), two
    ReLU layers each. The factorisation lets a fixed (s1, a) (the start state, a target) be
    encoded once and compared with many s2.
    """

    def __init__(self, obs_dim: int, act_dim: int, skills: int, hidden: int, features: int):
        super().__init__()
        self.skills, self.features = skills, features
        self.phi = nn.Sequential(nn.Linear(obs_dim + act_dim, hidden), nn.ReLU(), nn.Linear(hidden, hidden),
                                 nn.ReLU(), nn.Linear(hidden, skills * features))
        self.psi = nn.Sequential(nn.Linear(obs_dim, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(),
                                 nn.Linear(hidden, features))

    def encode(self, s1: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """phi(s1, a): (N, obs_dim), (N, act_dim) -> (N, K, features)."""
        return self.phi(torch.cat([s1, action], dim=1)).view(len(s1), self.skills, self.features)

    def embed(self, s2: torch.Tensor) -> torch.Tensor:
        """psi(s2): (N, obs_dim) -> (N, features)."""
        return self.psi(s2)

    def forward(self, s1: torch.Tensor, action: torch.Tensor, s2: torch.Tensor) -> torch.Tensor:
        """m(s1, a, s2, z) for every z: (N, K), >= 0."""
        return F.softplus(torch.einsum("nkd,nd->nk", self.encode(s1, action), self.embed(s2)))


def successor_td_loss(model: Callable[..., torch.Tensor], target: Callable[..., torch.Tensor], s1: torch.Tensor,
                      a1: torch.Tensor, s_next: torch.Tensor, a_next: torch.Tensor, not_done: torch.Tensor,
                      s2: torch.Tensor, gamma: float, weight: torch.Tensor | None = None,
                      heads: torch.Tensor | None = None) -> torch.Tensor:
    """The sampled forward-Bellman loss 1/2 ||m - T m_bar||^2_rho of K skills' SRs, up to a constant.

    Args:
        model: m(s1, a, s2) -> (N, K), K skills; trained.
        target: m_bar, the same signature; not differentiated (the bootstrap).
        s1, a1, s_next: transitions (N, .): a1 the first action, s_next the next state.
        a_next: the bootstrap's a' ~ pi(. | s_next, z): (N, K, act), one per skill, or (N, act),
            one per row (the row's own skill, with ``heads`` selecting it).
        not_done: (N,) 0 where s_next is terminal.
        s2: (N, .) states drawn from the marginal rho, independently of the transitions.
        gamma: the SR discount.
        weight: (N,) row weights (default 1): with every (s1, a1, s', a', s2) of a finite chain,
            weighted by its probability, the loss is exact rather than sampled.
        heads: (N, K) which skills' SRs learn from each row (default: all, off-policy, each
            bootstrapping on its own a'); LEADS gives each row to the skill that flew it.

    The gradient of skill z's part vanishes where
    m_z(s1, a1, .) rho(.) = (1 - gamma) P(. | s1, a1) + gamma E_{s', a'_z} m_bar_z(s', a'_z, .) rho(.).
    """
    m_neg = model(s1, a1, s2)
    m_pos = model(s1, a1, s_next)
    with torch.no_grad():
        if a_next.dim() == 2:
            boot = target(s_next, a_next, s2)
        else:
            n, k = a_next.shape[0], a_next.shape[1]
            rep = torch.arange(n).repeat_interleave(k)
            boot = target(s_next[rep], a_next.reshape(n * k, -1), s2[rep]).view(n, k, k)
            boot = boot.diagonal(dim1=1, dim2=2)  # [i, z] = m_bar_z(s'_i, a'_iz, s2_i)
        boot = boot * not_done[:, None]
    per_head = 0.5 * m_neg**2 - gamma * m_neg * boot - (1.0 - gamma) * m_pos
    per_row = (per_head if heads is None else per_head * heads).sum(1)
    if weight is None:
        return per_row.mean()
    return (weight * per_row).sum() / weight.sum()


class SuccessorLearner:
    """Adam on :func:`successor_td_loss`, with a Polyak target m_bar <- (1 - tau) m_bar + tau m.

    Args:
        model: any module m(s1, a, s2) -> (N, K) (:class:`SuccessorNet`; a table in the tests).
        lr: Adam learning rate.
        tau: target smoothing (1: the target is the model of the last step).
        gamma: the SR discount.
    """

    def __init__(self, model: nn.Module, lr: float, tau: float, gamma: float):
        self.model = model
        self.target = copy.deepcopy(model)
        for p in self.target.parameters():
            p.requires_grad_(False)
        self.opt = torch.optim.Adam(self.model.parameters(), lr=lr)
        self.tau, self.gamma = tau, gamma

    def update(self, s1, a1, s_next, a_next, not_done, s2, weight=None, heads=None) -> float:
        """One step on a minibatch (the arguments of :func:`successor_td_loss`, as tensors); the loss."""
        loss = successor_td_loss(self.model, self.target, s1, a1, s_next, a_next, not_done, s2, self.gamma, weight,
                                 heads)
        self.opt.zero_grad()
        loss.backward()
        self.opt.step()
        with torch.no_grad():
            for p, tp in zip(self.model.parameters(), self.target.parameters(), strict=True):
                tp.mul_(1.0 - self.tau).add_(self.tau * p)
        return loss.item()

    def state(self) -> dict[str, Any]:
        return {"model": module_state(self.model), "target": module_state(self.target),
                "adam": adam_state(self.opt)}

    def load(self, state: dict[str, Any]) -> None:
        load_module_state(self.model, state["model"])
        load_module_state(self.target, state["target"])
        load_adam_state(self.opt, state["adam"])


# -- LEADS as an attacker -------------------------------------------------------------------------


class LeadsConfig(SACAgentConfig):
    """The keys of ``sac`` (its learner on [s, onehot(z)]) and LEADS's own."""

    episodes_per_generation: int = Field(1, ge=1, le=256)
    """episodes of each skill per generation (a generation flies skills x this many, each its own seed)"""
    frame_stride: int = Field(4, ge=1, le=1000)
    """one transition every frame_stride frames enters the replay buffer (4 here: a generation flies
    skills x episodes_per_generation episodes, and the buffer must hold every skill's)"""
    skills: int = Field(8, ge=2, le=64)
    """number of skills z; each is one candidate per generation, with its own best episode and trace"""
    skill_init_scale: float = Field(5.0, ge=0.0, le=1000.0)
    """the actor's first-layer weights of the skill inputs start this many times torch's default scale, so
    that the skills start as different policies (LEADS's rewards compare the skills: identical skills give
    them nothing to compare)"""
    lambda_leads: float = Field(3.0, ge=0.0, le=1000.0)
    """weight of the LEADS reward clip(r_mi + u_t) beside the attack reward d (deg); at 1 or less the
    attack pulls the skills together (README, LEADS)"""
    leads_clamp: float = Field(10.0, gt=0.0, le=1000.0)
    """r_mi + u_t is clipped to +-leads_clamp before its weight (its log-ratios sum over skills)"""
    sr_gamma: float = Field(0.95, ge=0.0, lt=1.0)
    """discount of the successor representation, per SR step"""
    sr_step_frames: int = Field(100, ge=1, le=100_000)
    """frames of one SR step s -> s' (100: 1 s; with sr_gamma 0.95 a horizon of about 20 s)"""
    sr_stride: int = Field(10, ge=1, le=100_000)
    """one SR transition every sr_stride frames enters the SR buffer"""
    sr_buffer_size: int = Field(20_000, ge=1, le=1_000_000)
    """SR transitions held (kept in the JSON checkpoint, base64 float32)"""
    sr_hidden: int = Field(128, ge=1, le=2048)
    """units of each of the two hidden layers of phi and of psi"""
    sr_features: int = Field(32, ge=1, le=1024)
    """size of the embeddings phi(s1, a)_z and psi(s2)"""
    sr_lr: float = Field(1e-3, gt=0.0, le=1.0)
    """Adam learning rate of the SR"""
    sr_tau: float = Field(0.05, gt=0.0, le=1.0)
    """smoothing of the SR's bootstrap target (Polyak; a TD fixed point with sr_gamma near 1 needs many
    target moves: 0.05 lets a campaign's few hundred SR steps per generation reach it)"""
    sr_batch: int = Field(256, ge=1, le=65_536)
    """SR transitions in a minibatch"""
    sr_updates: int = Field(100, ge=0, le=100_000)
    """SR steps per generation"""
    novelty_history: int = Field(8, ge=1, le=1000)
    """earlier generations' SRs kept for the under-visited term of u_t"""
    target_candidates: int = Field(512, ge=1, le=100_000)
    """states of each skill's generation scored by u_t for its target (the argmax)"""


@dataclass
class _Anchors:
    """What one generation's rewards need, computed once after the SR step (not state: rebuilt each tell).

    start: phi(s0, a0_z)_z, (K, d); repel: phi(s_z^{t-1}, a_z)_z, (K, d) or None in the first
    generation; past: the earlier SRs as (psi_k, phi_k(s0, a0_z)_z) pairs; targets: psi(s_z^t), (K, d).
    """

    start: torch.Tensor
    repel: torch.Tensor | None
    past: list[tuple[nn.Module, torch.Tensor]]
    targets: torch.Tensor | None = None


def _log_ratio(anchor: torch.Tensor, psi: torch.Tensor) -> torch.Tensor:
    """log m(anchor_z -> s, z) for every s and z: anchors (K, d), psi(s) (N, d) -> (N, K)."""
    return torch.log(F.softplus(psi @ anchor.T).clamp_min(RATIO_FLOOR))


@register
class Leads(SAC):
    """The attacker ``leads``: one SAC policy pi(a | s, z) for ``skills`` skills, on d plus the LEADS reward.

    Each generation asks for ``episodes_per_generation`` candidates of every skill (skill-major
    order), each labelled ``group = "skill-z"``; see the module docstring for the reward.
    """

    name = "leads"
    Config = LeadsConfig
    DEGENERATE: ClassVar[dict | None] = None

    def __init__(self, params, space, rng):
        super().__init__(params, space, rng)
        c = self.config
        with torch.no_grad():  # symmetry breaking: the skills start as different policies
            self.learner.actor.fc1.weight[:, OBS_DIM:] *= c.skill_init_scale
        ss = np.random.SeedSequence([self.seed, seeds.LEADS]).generate_state(3)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(int(ss[0]))
            net = SuccessorNet(OBS_DIM, ACTION_DIM, c.skills, c.sr_hidden, c.sr_features)
        self.sr = SuccessorLearner(net, c.sr_lr, c.sr_tau, c.sr_gamma)
        self.sr_gen = torch.Generator().manual_seed(int(ss[1]))  # a' ~ pi(. | s', z) of the bootstrap
        self.sr_rng = np.random.default_rng(int(ss[2]))
        self.sr_buffer = ReplayBuffer(c.sr_buffer_size, OBS_DIM + c.skills, ACTION_DIM)  # [s, onehot(z)]
        self.sr_trained = False
        self.start: np.ndarray | None = None  # s0, (OBS_DIM,)
        self.targets: np.ndarray | None = None  # s_z, (K, OBS_DIM)
        self.history: list[tuple[nn.Module, torch.Tensor]] = []  # (psi_k, phi_k(s0, a0_z)_z), oldest first
        self._anchors: _Anchors | None = None

    def _learner_obs_dim(self) -> int:
        return OBS_DIM + self.config.skills

    # -- the skills ---------------------------------------------------------------------------

    def skill_of(self, i: int) -> int:
        """The skill of candidate ``i`` of a generation (skill-major order)."""
        return i // self.config.episodes_per_generation

    def actor_theta(self, skill: int = 0) -> np.ndarray:
        """Skill ``skill``'s actor as a plain ``gaussian_mlp``, (space.dim,) float64."""
        return fold_skill(self.learner.actor, skill)

    def _ask(self) -> list[Candidate]:
        c = self.config
        return [Candidate(self.actor_theta(z), group=f"skill-{z}")
                for z in range(c.skills) for _ in range(c.episodes_per_generation)]

    def _mean_action(self, states: np.ndarray, skills: np.ndarray | int) -> torch.Tensor:
        """tanh(mu(s, z)), the actor's mean action: (N, OBS_DIM) -> (N, 2)."""
        with torch.no_grad():
            mean, _ = self.learner.actor(torch.as_tensor(with_skill(states, skills, self.config.skills)))
        return torch.tanh(mean)

    def _anchor(self, states: np.ndarray) -> torch.Tensor:
        """phi(s_z, a_z)_z for one state per skill, (K, OBS_DIM) -> (K, d), a_z the mean action of skill z."""
        k = self.config.skills
        with torch.no_grad():
            phi = self.sr.model.encode(torch.as_tensor(states, dtype=torch.float32),
                                       self._mean_action(states, np.arange(k)))
        return phi[torch.arange(k), torch.arange(k)]

    def _store(self, asked: list[Candidate], results: list[Result]) -> int:
        c, n = self.config, 0
        for i, r in enumerate(results):
            z = self.skill_of(i)
            tr = episode_transitions(r, c.frame_stride, c.trip_terminal)
            if tr is not None:
                s, a, rew, s2, done = tr
                self.buffer.add(with_skill(s, z, c.skills), a, rew, with_skill(s2, z, c.skills), done)
                n += len(s)
            sr = successor_transitions(r, c.sr_step_frames, c.sr_stride)
            if sr is not None:
                s, a, s2, done = sr
                self.sr_buffer.add(with_skill(s, z, c.skills), a, np.zeros(len(s), np.float32),
                                   with_skill(s2, z, c.skills), done)
        return n

    # -- the novelty --------------------------------------------------------------------------

    def novelty(self, states: np.ndarray, skills: np.ndarray,
                anchors: _Anchors | None = None) -> dict[str, np.ndarray]:
        """u_t(s, z) and its three terms (the module docstring), each (N,), for states (N, OBS_DIM), skills (N,).

        Terms without their ingredients are 0: the under-visited one before any earlier SR is
        kept, the repulsion before the first targets.
        """
        a = anchors or self._anchors
        n, k = len(states), self.config.skills
        if a is None:
            zero = np.zeros(n, np.float32)
            return {"novelty": zero, "u_explore": zero, "u_repulsion": zero, "u_skills": zero}
        z = torch.as_tensor(np.asarray(skills), dtype=torch.long)
        rows = torch.arange(n)
        s = torch.as_tensor(states, dtype=torch.float32)
        with torch.no_grad():
            psi = self.sr.model.embed(s)
            log_start = _log_ratio(a.start, psi)  # (N, K): log m_t(s0, s, z')
            own = log_start[rows, z]
            skills_term = k * own - log_start.sum(1)  # sum_{z' != z} [log m(s0, s, z) - log m(s0, s, z')]
            if a.past:
                past = sum(F.softplus(past_psi(s) @ anchor.T).sum(1) for past_psi, anchor in a.past)
                explore = own - torch.log(past.clamp_min(RATIO_FLOOR))
            else:
                explore = torch.zeros(n)
            if a.repel is not None:
                log_rep = _log_ratio(a.repel, psi)
                repulsion = k * log_rep[rows, z] - log_rep.sum(1)
            else:
                repulsion = torch.zeros(n)
        u = explore + repulsion + skills_term
        return {"novelty": u.numpy(), "u_explore": explore.numpy(), "u_repulsion": repulsion.numpy(),
                "u_skills": skills_term.numpy()}

    def mi_reward(self, obs: np.ndarray, actions: np.ndarray, skills: np.ndarray) -> np.ndarray:
        """r_mi = log(m(s, a, s_z, z) / (1 + sum_z' m(s, a, s_z, z'))), (N,); zeros before the first targets."""
        a = self._anchors
        if a is None or a.targets is None:
            return np.zeros(len(obs), np.float32)
        z = torch.as_tensor(np.asarray(skills), dtype=torch.long)
        with torch.no_grad():
            phi = self.sr.model.encode(torch.as_tensor(obs, dtype=torch.float32),
                                       torch.as_tensor(actions, dtype=torch.float32))
            m = F.softplus(torch.einsum("nkd,nd->nk", phi, a.targets[z]))
            own = m[torch.arange(len(obs)), z]
            return (torch.log(own.clamp_min(RATIO_FLOOR)) - torch.log1p(m.sum(1))).numpy()

    # -- a generation -------------------------------------------------------------------------

    def _train_successor(self) -> float:
        """``sr_updates`` steps; each skill's SR learns from its own transitions (the SR steps are
        sr_step_frames long: the frames after a1 are the flying skill's)."""
        c = self.config
        losses = []
        for _ in range(c.sr_updates):
            b = self.sr_buffer.sample(c.sr_batch, self.sr_rng)
            s2 = self.sr_buffer.next_obs[self.sr_rng.integers(0, self.sr_buffer.size, c.sr_batch), :OBS_DIM]
            next_obs = torch.as_tensor(b.next_obs)
            with torch.no_grad():
                a_next, _ = self.learner.actor.sample(next_obs, self.sr_gen)
            heads = torch.as_tensor(b.obs[:, OBS_DIM:])
            losses.append(self.sr.update(torch.as_tensor(b.obs[:, :OBS_DIM]), torch.as_tensor(b.actions),
                                         next_obs[:, :OBS_DIM], a_next, torch.as_tensor(1.0 - b.dones),
                                         torch.as_tensor(s2), heads=heads))
        return float(np.mean(losses)) if losses else 0.0

    def _mi_bound(self, per_skill: list[np.ndarray], per_skill_actions: list[np.ndarray]) -> float:
        """The talk's MI lower bound on this generation's states: s1, s2 ~ p(s | z), a the action taken at s1."""
        vals = []
        for z, (obs, act) in enumerate(zip(per_skill, per_skill_actions, strict=True)):
            if len(obs) < 2:
                continue
            i = self.sr_rng.integers(0, len(obs), 256)
            j = self.sr_rng.integers(0, len(obs), 256)
            with torch.no_grad():
                m = self.sr.model(torch.as_tensor(obs[i], dtype=torch.float32),
                                  torch.as_tensor(act[i], dtype=torch.float32),
                                  torch.as_tensor(obs[j], dtype=torch.float32))
            vals.append((torch.log(m[:, z].clamp_min(RATIO_FLOOR)) - torch.log1p(m.sum(1))).mean().item())
        return float(np.mean(vals)) if vals else 0.0

    def _before_updates(self, asked: list[Candidate], results: list[Result]) -> dict[str, float]:
        c, k = self.config, self.config.skills
        self._anchors = None  # this generation's, once the SR has learnt from it
        metrics: dict[str, float] = {}
        fit = np.array([r.fitness for r in results])
        of = np.array([self.skill_of(i) for i in range(len(results))])
        for z in range(k):
            metrics[f"leads/fitness_skill{z}"] = float(fit[of == z].mean())
        per_skill = [[] for _ in range(k)]
        per_skill_actions = [[] for _ in range(k)]
        for i, r in enumerate(results):
            if r.valid and r.observations is not None and len(r.observations) and r.actions is not None:
                per_skill[self.skill_of(i)].append(r.observations)
                per_skill_actions[self.skill_of(i)].append(r.actions)
        if not any(per_skill):
            return metrics
        starts = [r.observations[0] for r in results if r.valid and r.observations is not None and len(r.observations)]
        self.start = np.mean(starts, axis=0).astype(np.float32)
        if self.sr_trained:
            # The SR of the last generation joins the past (the paper's m_k, k < t), with its policy's anchor.
            past_anchor = self._anchor(np.repeat(self.start[None], k, 0))
            self.history.append((copy.deepcopy(self.sr.model.psi), past_anchor))
            del self.history[: -c.novelty_history]
        if c.sr_updates == 0 or self.sr_buffer.size == 0:
            return metrics
        metrics["leads/sr_loss"] = self._train_successor()
        self.sr_trained = True

        start = self._anchor(np.repeat(self.start[None], k, 0))
        repel = None if self.targets is None else self._anchor(self.targets)
        anchors = _Anchors(start, repel, list(self.history))
        states = [np.concatenate(p).astype(np.float32) if p else np.zeros((0, OBS_DIM), np.float32)
                  for p in per_skill]
        actions = [np.concatenate(p).astype(np.float32) if p else np.zeros((0, ACTION_DIM), np.float32)
                   for p in per_skill_actions]
        metrics["leads/mi_bound"] = self._mi_bound(states, actions)
        targets = self.targets.copy() if self.targets is not None else np.repeat(self.start[None], k, 0)
        best_u = []
        for z in range(k):
            if not len(states[z]):
                continue
            cand = states[z]
            if len(cand) > c.target_candidates:
                cand = cand[np.sort(self.sr_rng.choice(len(cand), c.target_candidates, replace=False))]
            u = self.novelty(cand, np.full(len(cand), z), anchors)["novelty"]
            targets[z] = cand[int(np.argmax(u))]
            best_u.append(float(u.max()))
        self.targets = targets
        with torch.no_grad():
            anchors.targets = self.sr.model.embed(torch.as_tensor(targets))
        self._anchors = anchors
        metrics["leads/target_novelty"] = float(np.mean(best_u))
        metrics["leads/history"] = float(len(self.history))
        return metrics

    def _reward(self, batch: Batch) -> tuple[np.ndarray, dict[str, float]]:
        c = self.config
        skills = batch.obs[:, OBS_DIM:].argmax(1)
        r_attack = batch.rewards
        r_mi = self.mi_reward(batch.obs[:, :OBS_DIM], batch.actions, skills)
        u = self.novelty(batch.next_obs[:, :OBS_DIM], skills)
        r_leads = np.clip(r_mi + u["novelty"], -c.leads_clamp, c.leads_clamp)
        r = (r_attack + c.lambda_leads * r_leads).astype(np.float32)
        terms = {"leads/r_attack": r_attack, "leads/r_mi": r_mi, "leads/r_leads": r_leads, "leads/reward": r,
                 **{f"leads/{key}": v for key, v in u.items()}}
        return r, {key: float(np.mean(v)) for key, v in terms.items()}

    def _state(self) -> dict[str, Any]:
        return {**super()._state(), "sr": self.sr.state(), "sr_gen": generator_state(self.sr_gen),
                "sr_rng": self.sr_rng.bit_generator.state, "sr_buffer": self.sr_buffer.state(),
                "sr_trained": self.sr_trained, "start": self.start, "targets": self.targets,
                "history": [{"psi": module_state(psi), "anchor": tensor_state(anchor)}
                            for psi, anchor in self.history]}

    def _load(self, state: dict[str, Any]) -> None:
        super()._load(state)
        self.sr.load(state["sr"])
        load_generator_state(self.sr_gen, state["sr_gen"])
        self.sr_rng.bit_generator.state = state["sr_rng"]
        self.sr_buffer.load(state["sr_buffer"])
        self.sr_trained = bool(state["sr_trained"])
        self.start = None if state["start"] is None else np.asarray(state["start"], dtype=np.float32)
        self.targets = None if state["targets"] is None else np.asarray(state["targets"], dtype=np.float32)
        self.history = []
        for h in state["history"]:
            psi = copy.deepcopy(self.sr.model.psi)
            load_module_state(psi, h["psi"])
            self.history.append((psi, load_tensor(h["anchor"])))
        self._anchors = None
