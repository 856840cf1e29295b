"""Curiosity-ES: an evolution strategy whose fitness mixes the attack with curiosity.

Source: the thesis talk (Curiosity-ES; its defaults from the authors' published code), on the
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
transitions (``curiosity_return``; the talk's sum is the other choice), computed with the model as
it was *before* this generation's training (what was new to it). With phi = 1 the agent is the
plain ES, candidate for candidate. ``curiosity/corr_extrinsic`` logs the population's correlation
of f^i with f^e: whether curiosity pulls the ES towards the attack or away from it.

Invalid episodes (``Result.valid`` False) are ranked with the campaign's penalty fitness (the
generation's worst valid fitness), no curiosity bonus, and never train the curiosity model.
"""

from __future__ import annotations

from typing import ClassVar, Literal

import numpy as np
import torch
from pydantic import Field
from torch import nn

from ast_toolkit.agents.base import Candidate, Result, register
from ast_toolkit.agents.es import ES, ESConfig, zscore
from ast_toolkit.agents.torch_codec import (
    adam_state,
    generator_state,
    load_adam_state,
    load_generator_state,
    load_module_state,
    module_state,
)
from ast_toolkit.contract import ACTION_DIM, OBS_DIM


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


def transitions(observations: np.ndarray, actions: np.ndarray, stride: int) -> tuple[np.ndarray, ...]:
    """(s, a, s') every ``stride`` frames of one episode: (N, 17), (N, 2), (N, 17) float32."""
    idx = np.arange(0, len(observations) - 1, stride)
    return (observations[idx].astype(np.float32), actions[idx].astype(np.float32),
            observations[idx + 1].astype(np.float32))


class CuriosityESConfig(ESConfig):
    phi: float = Field(0.7, ge=0.0, le=1.0)
    """weight of the extrinsic fitness in f^g (1 = the plain ES)"""
    icm_learning_rate: float = Field(1e-4, gt=0.0)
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
    """f^i of an episode: the mean of its transitions' curiosity, or their sum (the talk's). The
    sum grows with the episode's length, and a trip ends an episode (monitor.on_trip = "stop"), so
    with "sum" the curiosity term pays the ES to *avoid* tripping; "mean" does not."""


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
        seed = int(np.random.SeedSequence([state["state"] % 2**63, state["inc"] % 2**63, 7]).generate_state(1)[0])
        self.torch_gen = torch.Generator().manual_seed(seed)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            self.icm = ICM(c.icm_hidden, c.icm_features).double()
        self.opt = torch.optim.Adam(self.icm.parameters(), lr=c.icm_learning_rate)

    @property
    def wants_transitions(self) -> bool:
        return self.config.phi < 1.0

    def curiosity(self, observations: np.ndarray, actions: np.ndarray) -> float:
        """An episode's curiosity return under the current ICM: mean forward error of its transitions."""
        s, a, s2 = (torch.from_numpy(x).double() for x in transitions(observations, actions, self.config.stride))
        with torch.no_grad():
            forward, _ = self.icm.losses(s, a, s2)
        if not len(forward):
            return 0.0
        return float(forward.sum()) if self.config.curiosity_return == "sum" else float(forward.mean())

    def train_icm(self, batches: list[tuple[np.ndarray, ...]]) -> float:
        """Train the ICM on the given transitions; return the mean loss of the last epoch."""
        c = self.config
        s, a, s2 = (torch.from_numpy(np.concatenate(parts)).double() for parts in zip(*batches, strict=True))
        n, last = len(s), 0.0
        for _ in range(c.icm_epochs):
            order = torch.randperm(n, generator=self.torch_gen)
            total = 0.0
            for i in range(0, n, c.icm_batch):
                j = order[i : i + c.icm_batch]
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
        if c.phi >= 1.0:
            return zscore(fitness), {}
        have = [r.valid and r.observations is not None and r.actions is not None and len(r.observations) > 1
                for r in results]
        f_i = np.array([self.curiosity(r.observations, r.actions) if ok else 0.0
                        for r, ok in zip(results, have, strict=True)])
        batches = [transitions(r.observations, r.actions, c.stride) for r, ok in zip(results, have, strict=True)
                   if ok]
        loss = self.train_icm(batches) if batches else 0.0
        shaped = c.phi * zscore(fitness) + (1.0 - c.phi) * zscore(f_i)
        # Whether the curiosity pulls the ES the same way as the attack: the population's
        # correlation of f^i with f^e (0 when either is constant).
        corr = float(np.corrcoef(f_i, fitness)[0, 1]) if f_i.std() > 0.0 and fitness.std() > 0.0 else 0.0
        return shaped, {"curiosity/mean_return": float(f_i.mean()), "curiosity/icm_loss": loss,
                        "curiosity/corr_extrinsic": corr}

    def _state(self) -> dict:
        return {
            "theta": self.theta,
            "icm": module_state(self.icm),
            "adam": adam_state(self.opt),
            "torch_gen": generator_state(self.torch_gen),
        }

    def _load(self, state: dict) -> None:
        self.theta = np.asarray(state["theta"], dtype=np.float64)
        load_module_state(self.icm, state["icm"])
        load_adam_state(self.opt, state["adam"])
        load_generator_state(self.torch_gen, state["torch_gen"])
