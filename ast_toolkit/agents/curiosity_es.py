"""Curiosity-ES: an evolution strategy whose fitness mixes the attack with curiosity.

Source: Le Tolguenec et al., "Curiosity Creates Diversity in Policy Search", ACM TELO 2023 (its defaults from the authors' published code), on the
ES of :mod:`ast_toolkit.agents.es` and the Intrinsic Curiosity Module of Pathak et al. (2017),
*Curiosity-driven Exploration by Self-supervised Prediction*. The update uses::

    f^g = phi * z(f^e) + (1 - phi) * z(f^i)

with f^e the episode's extrinsic fitness (the campaign objective, the lanes' discrepancy), f^i its
curiosity return and z the normalisation across the current population. The ICM (torch):

* a state encoder  phi(s): 17 -> hidden -> features (tanh);
* a forward model  f(phi(s), a) -> phi(s') in feature space;
* an inverse model g(phi(s), phi(s')) -> a;

loss = beta * |f(phi(s), a) - phi(s')|^2 / 2 + (1 - beta) * |g(phi(s), phi(s')) - a|^2, trained
every generation (Adam) on the transitions the population produced, one transition every
``stride`` frames. The intrinsic reward of a transition is its forward-model error
|f(phi(s), a) - phi(s')|^2 / 2, and an episode's curiosity return f^i is the mean over its
transitions (``curiosity_return``; the paper's sum is the other choice), computed with the model as
it was *before* this generation's training (what was new to it). With phi = 1 the agent is the
plain ES, candidate for candidate. ``curiosity/corr_extrinsic`` logs the population's correlation
of f^i with f^e: whether curiosity pulls the ES towards the attack or away from it.

Variants (keys of the config; the defaults are the ICM with learned features and z-scores):

* ``intrinsic = "rnd"``: Random Network Distillation (Burda et al. 2018, *Exploration by Random
  Network Distillation*): a fixed random target network psi(s): 17 -> hidden -> features and a
  predictor trained to match it; the intrinsic reward of a frame is |pred(s) - psi(s)|^2 / 2, high
  on states unlike those trained on. No action enters, so it cannot be fooled by unpredictable
  inputs, and there is no encoder to collapse. The ``icm_*`` keys size and train it.
* ``intrinsic = "descriptor"``: curiosity over the behaviour descriptors (:mod:`ast_toolkit.measures.behaviour`):
  f^i is the mean distance of the episode's descriptor to its ``descriptor_k`` nearest descriptors in
  an archive of every earlier valid episode (the novelty of NS-ES; mixed with f^e this is Conti et
  al.'s NSR-ES). A kNN archive rather than a learned model of descriptors: a descriptor is four
  numbers per episode with nothing to predict it from but theta, so a model would need hundreds
  of episodes before its error meant anything, while the kNN distance is exact from the second
  generation, has no parameters to seed or checkpoint, and rewards the cells the coverage counts.
* ``icm_encoder = "random"``: the ICM's encoder stays at its random initialisation (the random
  features of Burda et al. 2018, *Large-Scale Study of Curiosity-Driven Learning*), so the features
  cannot collapse; ``curiosity/feature_std`` (the mean per-feature standard deviation of phi(s)
  over the generation's transitions, before training) is the collapse diagnostic either way.
* ``normalise = "rank"``: each term is replaced by its centred rank in the population (ties share
  their mean rank; values in [-0.5, 0.5], Salimans et al. 2017) before mixing, instead of z-scores:
  each term keeps its order and loses its scale, so an outlier in either cannot dominate (one trip
  among 28 under the sparse objective has z = 5.2, rank 0.5). Centred ranks of n distinct values
  have a standard deviation of about 0.29 where z-scores have 1: at the same learning rate the ES
  steps about 0.29 times as far.

Invalid episodes (``Result.valid`` False) are ranked with the campaign's penalty fitness (the
generation's worst valid fitness), no curiosity bonus, and never train the curiosity model (nor
join the descriptor archive).
"""

from __future__ import annotations

from typing import ClassVar, Literal

import numpy as np
import torch
from pydantic import Field
from torch import nn

import ast_toolkit.seeds as seeds
from ast_toolkit.agents.base import Candidate, Result, register
from ast_toolkit.agents.es import ES, ESConfig, zscore
from ast_toolkit.agents.ns_es import novelty
from ast_toolkit.agents.torch_codec import (
    adam_state,
    generator_state,
    load_adam_state,
    load_generator_state,
    load_module_state,
    module_state,
)
from ast_toolkit.contract import ACTION_DIM, OBS_DIM
from ast_toolkit.measures.behaviour import DESCRIPTORS


class ICM(nn.Module):
    """Intrinsic Curiosity Module: encoder, forward model in feature space, inverse model."""

    def __init__(self, hidden: int = 32, features: int = 32):
        super().__init__()
        self.encoder = nn.Sequential(nn.Linear(OBS_DIM, hidden), nn.Tanh(), nn.Linear(hidden, features), nn.Tanh())
        self.forward_model = nn.Sequential(nn.Linear(features + ACTION_DIM, hidden), nn.Tanh(),
                                           nn.Linear(hidden, features))
        self.inverse_model = nn.Sequential(nn.Linear(2 * features, hidden), nn.Tanh(), nn.Linear(hidden, ACTION_DIM))

    def losses(self, s: torch.Tensor, a: torch.Tensor, s2: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-transition forward error (N,) and inverse error (N,)."""
        f, f2 = self.encoder(s), self.encoder(s2)
        pred = self.forward_model(torch.cat([f, a], dim=1))
        forward = 0.5 * ((pred - f2.detach()) ** 2).sum(dim=1)
        inverse = ((self.inverse_model(torch.cat([f, f2], dim=1)) - a) ** 2).sum(dim=1)
        return forward, inverse


class RND(nn.Module):
    """Random Network Distillation: a fixed random target network and a predictor trained to match it."""

    def __init__(self, hidden: int = 32, features: int = 32):
        super().__init__()
        self.target = nn.Sequential(nn.Linear(OBS_DIM, hidden), nn.Tanh(), nn.Linear(hidden, features))
        self.predictor = nn.Sequential(nn.Linear(OBS_DIM, hidden), nn.Tanh(), nn.Linear(hidden, features))
        self.target.requires_grad_(False)

    def losses(self, s: torch.Tensor) -> torch.Tensor:
        """Per-state prediction error |pred(s) - psi(s)|^2 / 2, (N,)."""
        return 0.5 * ((self.predictor(s) - self.target(s)) ** 2).sum(dim=1)


def centred_ranks(x: np.ndarray) -> np.ndarray:
    """Ranks of ``x`` scaled to [-0.5, 0.5], ties sharing their mean rank; zeros when n < 2 or all equal."""
    n = len(x)
    if n < 2:
        return np.zeros(n)
    order = np.argsort(x, kind="stable")
    ranks = np.empty(n)
    ranks[order] = np.arange(n, dtype=np.float64)
    values, inverse = np.unique(x, return_inverse=True)
    mean_rank = np.bincount(inverse, weights=ranks) / np.bincount(inverse)
    return mean_rank[inverse] / (n - 1) - 0.5


NORMALISE = {"z": zscore, "rank": centred_ranks}


def transitions(observations: np.ndarray, actions: np.ndarray, stride: int) -> tuple[np.ndarray, ...]:
    """(s, a, s') every ``stride`` frames of one episode: (N, 17), (N, 2), (N, 17) float32."""
    idx = np.arange(0, len(observations) - 1, stride)
    return (observations[idx].astype(np.float32), actions[idx].astype(np.float32),
            observations[idx + 1].astype(np.float32))


class CuriosityESConfig(ESConfig):
    phi: float = Field(0.7, ge=0.0, le=1.0)
    """weight of the extrinsic fitness in f^g (1 = the plain ES)"""
    icm_learning_rate: float = Field(1e-4, gt=0.0, le=1.0)
    """Adam learning rate of the ICM"""
    icm_hidden: int = Field(32, ge=1, le=1024)
    """hidden units of the ICM's networks"""
    icm_features: int = Field(32, ge=1, le=1024)
    """size of the ICM's feature space"""
    icm_beta: float = Field(0.2, ge=0.0, le=1.0)
    """weight of the forward loss against the inverse loss"""
    icm_epochs: int = Field(1, ge=1, le=100)
    """passes over a generation's transitions"""
    icm_batch: int = Field(256, ge=1, le=65_536)
    """minibatch size"""
    stride: int = Field(10, ge=1, le=1000)
    """one transition every stride frames (10 = one per 0.1 s)"""
    curiosity_return: Literal["mean", "sum"] = "mean"
    """f^i of an episode: the mean of its transitions' curiosity, or their sum (the paper's). The
    sum grows with the episode's length, and a trip ends an episode (monitor.on_trip = "stop"), so
    with "sum" the curiosity term pays the ES to *avoid* tripping; "mean" does not."""
    intrinsic: Literal["icm", "rnd", "descriptor"] = "icm"
    """source of f^i: the ICM's forward error, Random Network Distillation's prediction error of the
    observations, or the kNN novelty of the episode's behaviour descriptor (module docstring)"""
    icm_encoder: Literal["learned", "random"] = "learned"
    """the ICM's state encoder: trained with the inverse and forward losses, or kept at its random
    initialisation (random features: they cannot collapse)"""
    descriptor_k: int = Field(10, ge=1, le=10_000)
    """nearest neighbours of the descriptor novelty (intrinsic = "descriptor")"""
    normalise: Literal["z", "rank"] = "z"
    """normalisation of f^e and of f^i across the population before mixing: z-scores or centred ranks"""


@register
class CuriosityES(ES):
    name = "curiosity_es"
    Config = CuriosityESConfig
    default_policy = "mlp"
    DEGENERATE: ClassVar[dict] = {"sigma": 0.0}

    def __init__(self, params, space, rng):
        super().__init__(params, space, rng)
        c = self.config
        # Seeded from the generator's state without drawing from it: with phi = 1 the ES samples
        # exactly what the plain ES samples.
        state = self.rng.bit_generator.state["state"]
        seed = int(np.random.SeedSequence([state["state"] % 2**63, state["inc"] % 2**63, seeds.CURIOSITY_TORCH]).generate_state(1)[0])
        self.torch_gen = torch.Generator().manual_seed(seed)
        self.icm: ICM | None = None
        self.rnd: RND | None = None
        self.opt: torch.optim.Adam | None = None
        self.archive = np.zeros((0, len(DESCRIPTORS)))
        if c.intrinsic == "descriptor":
            self.append_only = ("archive",)  # the archive only grows: the campaign's history file keeps it
        else:
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(seed)
                if c.intrinsic == "icm":
                    self.icm = ICM(c.icm_hidden, c.icm_features).double()
                    if c.icm_encoder == "random":
                        self.icm.encoder.requires_grad_(False)
                    model = self.icm
                else:
                    self.rnd = model = RND(c.icm_hidden, c.icm_features).double()
            self.opt = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=c.icm_learning_rate)

    @property
    def wants_transitions(self) -> bool:
        return self.config.phi < 1.0 and self.config.intrinsic != "descriptor"

    def curiosity(self, observations: np.ndarray, actions: np.ndarray) -> float:
        """An episode's curiosity return under the current model (ICM: the mean forward error of its
        transitions; RND: the mean prediction error of their states)."""
        s, a, s2 = (torch.from_numpy(x).double() for x in transitions(observations, actions, self.config.stride))
        with torch.no_grad():
            err = self.rnd.losses(s) if self.rnd is not None else self.icm.losses(s, a, s2)[0]
        if not len(err):
            return 0.0
        return float(err.sum()) if self.config.curiosity_return == "sum" else float(err.mean())

    def descriptor_novelty(self, descriptors: np.ndarray) -> np.ndarray:
        """Novelty of each descriptor row (n, 4) against the archive (against themselves while it is empty)."""
        descriptors = np.asarray(descriptors, dtype=np.float64).reshape(-1, len(DESCRIPTORS))
        return novelty(descriptors, self.archive if len(self.archive) else descriptors, self.config.descriptor_k)

    def feature_std(self, states: np.ndarray) -> float:
        """Mean over the ICM's features of their standard deviation over ``states`` (N, 17).

        0 when the encoder maps every state to the same point (collapsed features: the forward
        model then predicts phi(s') trivially and the curiosity vanishes whatever the flight did).
        """
        with torch.no_grad():
            feats = self.icm.encoder(torch.from_numpy(np.asarray(states)).double())
        return float(feats.std(dim=0, unbiased=False).mean()) if len(feats) else 0.0

    def train_icm(self, batches: list[tuple[np.ndarray, ...]]) -> float:
        """Train the curiosity model (ICM or RND) on the given transitions; return the mean loss of the last epoch."""
        c = self.config
        s, a, s2 = (torch.from_numpy(np.concatenate(parts)).double() for parts in zip(*batches, strict=True))
        n, last = len(s), 0.0
        for _ in range(c.icm_epochs):
            order = torch.randperm(n, generator=self.torch_gen)
            total = 0.0
            for i in range(0, n, c.icm_batch):
                j = order[i : i + c.icm_batch]
                if self.rnd is not None:
                    loss = self.rnd.losses(s[j]).mean()
                else:
                    forward, inverse = self.icm.losses(s[j], a[j], s2[j])
                    loss = (c.icm_beta * forward + (1.0 - c.icm_beta) * inverse).mean()
                self.opt.zero_grad()
                loss.backward()
                self.opt.step()
                total += float(loss.detach()) * len(j)
            last = total / max(n, 1)
        return last

    def shaped_fitness(self, asked: list[Candidate], results: list[Result], fitness: np.ndarray):
        c = self.config
        norm = NORMALISE[c.normalise]
        if c.phi >= 1.0:
            return norm(fitness), {}
        if c.intrinsic == "descriptor":
            f_i, metrics = self._descriptor_curiosity(results)
        else:
            f_i, metrics = self._model_curiosity(results)
        shaped = c.phi * norm(fitness) + (1.0 - c.phi) * norm(f_i)
        # Whether the curiosity pulls the ES the same way as the attack: the population's
        # correlation of f^i with f^e (0 when either is constant).
        corr = float(np.corrcoef(f_i, fitness)[0, 1]) if f_i.std() > 0.0 and fitness.std() > 0.0 else 0.0
        return shaped, {"curiosity/mean_return": float(f_i.mean()), **metrics, "curiosity/corr_extrinsic": corr}

    def _model_curiosity(self, results: list[Result]) -> tuple[np.ndarray, dict[str, float]]:
        """f^i under the ICM or RND as it was before this generation, which then trains on it."""
        c = self.config
        have = [r.valid and r.observations is not None and r.actions is not None and len(r.observations) > 1
                for r in results]
        f_i = np.array([self.curiosity(r.observations, r.actions) if ok else 0.0
                        for r, ok in zip(results, have, strict=True)])
        batches = [transitions(r.observations, r.actions, c.stride) for r, ok in zip(results, have, strict=True)
                   if ok]
        metrics = {}
        if self.icm is not None:
            metrics["curiosity/feature_std"] = (self.feature_std(np.concatenate([b[0] for b in batches]))
                                                if batches else 0.0)
        metrics["curiosity/icm_loss"] = self.train_icm(batches) if batches else 0.0
        return f_i, metrics

    def _descriptor_curiosity(self, results: list[Result]) -> tuple[np.ndarray, dict[str, float]]:
        """f^i = kNN novelty of the descriptors; invalid episodes get 0, then the valid ones join the archive."""
        valid = np.array([r.valid and r.descriptor is not None for r in results], dtype=bool)
        desc = np.array([r.descriptor for r, ok in zip(results, valid, strict=True) if ok],
                        dtype=np.float64).reshape(-1, len(DESCRIPTORS))
        f_i = np.zeros(len(results))
        f_i[valid] = self.descriptor_novelty(desc)
        self.archive = np.concatenate([self.archive, desc])
        return f_i, {"curiosity/archive": float(len(self.archive))}

    def _state(self) -> dict:
        if self.config.intrinsic == "descriptor":
            return {"theta": self.theta, "archive": self.archive}
        return {
            "theta": self.theta,
            self.config.intrinsic: module_state(self.icm if self.icm is not None else self.rnd),
            "adam": adam_state(self.opt),
            "torch_gen": generator_state(self.torch_gen),
        }

    def _load(self, state: dict) -> None:
        self.theta = np.asarray(state["theta"], dtype=np.float64)
        if self.config.intrinsic == "descriptor":
            self.archive = np.asarray(state["archive"], dtype=np.float64).reshape(-1, len(DESCRIPTORS))
            return
        load_module_state(self.icm if self.icm is not None else self.rnd, state[self.config.intrinsic])
        load_adam_state(self.opt, state["adam"])
        load_generator_state(self.torch_gen, state["torch_gen"])
