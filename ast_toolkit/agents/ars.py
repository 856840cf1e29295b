"""Augmented Random Search, versions V1 and V2 and their top-b variants.

Source: Mania, Guy and Recht (2018), *Simple random search provides a competitive approach to
reinforcement learning* (Algorithm 1); the policy-search lecture ("Augmented Random Search").
Each generation draws N directions delta_k ~ N(0, I), rolls out theta +- nu delta_k (2N
episodes), keeps the b directions with the largest max(r+_k, r-_k) and steps::

    theta <- theta + alpha / (b sigma_R) sum_{k in top b} (r+_k - r-_k) delta_k

where sigma_R is the standard deviation of the 2b returns used. V2 also normalises the policy's
input by the running mean and standard deviation of every state seen so far (the candidates of a
generation share one snapshot of it, passed as the policy's ``obs_mean`` / ``obs_std``). b = N
gives V1 / V2, b < N gives V1-t / V2-t. Linear policies by default, as in the paper.

Invalid episodes (``Result.valid`` False) are ranked with the campaign's penalty fitness, the
generation's worst valid fitness; they never move V2's state normaliser.
"""

from __future__ import annotations

from typing import ClassVar, Literal

import numpy as np
from pydantic import Field, model_validator

from ast_toolkit.agents.base import Agent, AgentConfig, Candidate, Result, register


class ARSConfig(AgentConfig):
    version: Literal["v1", "v2"] = "v2"
    """v2 normalises the policy's input by the running state statistics"""
    directions: int = Field(8, ge=1, le=10_000)
    """N, directions per generation (2N rollouts)"""
    top: int | None = Field(None, ge=1, le=10_000)
    """b, directions used in the update; None = all N"""
    step_size: float = Field(0.02, ge=0.0, le=10.0)
    """alpha"""
    noise: float = Field(0.03, ge=0.0, le=10.0)
    """nu, the exploration noise"""

    @model_validator(mode="after")
    def _top_within_directions(self):
        if self.top is not None and self.top > self.directions:
            raise ValueError(f"top ({self.top}) must not exceed directions ({self.directions})")
        return self


@register
class ARS(Agent):
    name = "ars"
    Config = ARSConfig
    default_policy = "linear"
    DEGENERATE: ClassVar[dict] = {"noise": 0.0}

    def __init__(self, params, space, rng):
        super().__init__(params, space, rng)
        self.theta = np.zeros(space.dim)
        self.deltas: np.ndarray | None = None
        self.obs_count = 0
        self.obs_sum: np.ndarray | None = None
        self.obs_sq_sum: np.ndarray | None = None

    def center(self) -> np.ndarray:
        return self.theta

    @property
    def wants_obs_stats(self) -> bool:
        return self.config.version == "v2"

    def _normaliser(self) -> dict:
        if self.config.version != "v2" or not self.obs_count:
            return {}
        mean = self.obs_sum / self.obs_count
        var = np.maximum(self.obs_sq_sum / self.obs_count - mean**2, 0.0)
        std = np.where(var > 1e-8, np.sqrt(var), 1.0)  # a constant input is passed as it is
        return {"obs_mean": mean, "obs_std": std}

    def _ask(self) -> list[Candidate]:
        n, nu = self.config.directions, self.config.noise
        self.deltas = self.rng.standard_normal((n, self.space.dim))
        extra = self._normaliser()
        out = []
        for d in self.deltas:
            out.append(Candidate(self.theta + nu * d, extra))
            out.append(Candidate(self.theta - nu * d, extra))
        return out

    def _tell(self, asked: list[Candidate], results: list[Result], fitness: np.ndarray) -> dict[str, float]:
        c = self.config
        r = fitness.reshape(c.directions, 2)
        b = c.top or c.directions
        top = np.argsort(-r.max(axis=1), kind="stable")[:b]
        sigma_r = float(r[top].std())
        if sigma_r > 0.0:
            step = c.step_size / (b * sigma_r) * ((r[top, 0] - r[top, 1]) @ self.deltas[top])
            self.theta = self.theta + step
        for res in results:
            if res.valid and res.obs_count:  # an invalid episode never moves the state normaliser
                if self.obs_sum is None:
                    self.obs_sum = np.zeros_like(res.obs_sum)
                    self.obs_sq_sum = np.zeros_like(res.obs_sq_sum)
                self.obs_sum = self.obs_sum + res.obs_sum
                self.obs_sq_sum = self.obs_sq_sum + res.obs_sq_sum
                self.obs_count += res.obs_count
        self.deltas = None
        return {"ars/sigma_r": sigma_r, "ars/theta_norm": float(np.linalg.norm(self.theta))}

    def _state(self) -> dict:
        return {"theta": self.theta, "obs_count": self.obs_count, "obs_sum": self.obs_sum,
                "obs_sq_sum": self.obs_sq_sum}

    def _load(self, state: dict) -> None:
        self.theta = np.asarray(state["theta"], dtype=np.float64)
        self.obs_count = int(state["obs_count"])
        self.obs_sum = None if state["obs_sum"] is None else np.asarray(state["obs_sum"], dtype=np.float64)
        self.obs_sq_sum = None if state["obs_sq_sum"] is None else np.asarray(state["obs_sq_sum"], dtype=np.float64)
