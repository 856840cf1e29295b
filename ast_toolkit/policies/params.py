"""Candidate policies of a parameter vector theta: what the search methods search over.

A :class:`Parameterisation` turns a flat vector ``theta`` (shape ``(dim,)``) into a
:class:`~ast_toolkit.policies.base.Policy`. Three are defined, by name in :data:`PARAMETERISATIONS`:

* ``mlp``: a closed-loop policy, a one-hidden-layer tanh network from the 17 scaled observations to
  the two actions; with 16 hidden units it has 17*16 + 16 + 16*2 + 2 = 322 weights. The forward
  pass is numpy, inside the rollout.
* ``linear``: a closed-loop ``tanh(M s + c)``, 2 * 17 + 2 = 36 weights (ARS's policy class).
* With ``parity`` (the scenario's ``campaign.parity_input``), ``mlp`` and ``linear`` also see the
  frame's parity (+1 on even frames, -1 on odd) as an 18th input: 338 and 38 weights.
* ``fourier``: an open-loop signal of time, ``u(t) = tanh(c0 + sum_k a_k sin(2 pi f_k t) + b_k
  cos(2 pi f_k t))`` and the same for the delay, over ``harmonics`` frequencies spaced
  logarithmically from ``f_min_hz`` (0.2 Hz) to ``f_max_hz``: by default 45 Hz, or 0.9 x the
  frame's Nyquist frequency where that is lower (22.5 Hz at a 20 ms frame), so no harmonic aliases;
  2 (1 + 2 harmonics) coefficients.
* ``tone``: a three-number signal for grid search: amplitude, frequency (log scale, 0.1 Hz to the
  same top frequency) and delay, each in [-1, 1], ``u(t) = amplitude * sin(2 pi f t)``.
* ``event``: event-timed phases (:mod:`ast_toolkit.policies.event`): two phases that start at
  events of the observation (flare entry, contact, a mode change, a height), and the delay; 11
  numbers in [-1, 1].
* ``square``, ``pulse``, ``m3211``, ``piecewise``: the input families engineers test first
  (:mod:`ast_toolkit.policies.families`): square waves and bang-bang from the lane rate, steps,
  pulses and doublets, the 3-2-1-1, each started by an event or a height, and sticky
  piecewise-constant signals over the whole episode; 9, 7, 6 and 17 numbers in [-1, 1].
* ``battery``: one number in [-1, 1] naming one of the 139 scripted attacks engineers fly first
  (:mod:`ast_toolkit.policies.battery`), in their order: grid search with 139 points flies each once.

The signals count time in frames of the scenario's ``fcc.frame_s`` (:func:`parameterisation` takes
it; a spec without ``frame_s`` is the 10 ms frame it was saved for).
* ``gaussian_mlp``: the stochastic actor of the SAC attackers (:mod:`ast_toolkit.agents.sac`),
  ``a = tanh(mu(s) + sigma(s) eps)``, two ReLU layers of ``hidden`` units, eps drawn from the
  episode's generator (so a rollout is reproducible from its seed); 17 h + h + h^2 + h + 4 h + 4
  weights (628 with 16 units, 5,572 with 64).

All policies here are plain data (:meth:`Policy.spec`), so a trace or checkpoint can hold them.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ast_toolkit.contract import ACTION_DIM, OBS_DIM
from ast_toolkit.policies.base import (
    DEFAULT_FRAME_S,
    Policy,
    check_below_nyquist,
    policy_from_spec,
    top_frequency_hz,
)
from ast_toolkit.policies.battery import battery_policy
from ast_toolkit.policies.branch import SEGMENT_SHAPE, branch_policy
from ast_toolkit.policies.event import EVENT_DIM, event_policy
from ast_toolkit.policies.families import FAMILY_DIMS, family_policy

#: Bounds of the Gaussian actor's log standard deviation (a tanh squashes the raw head into them).
LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0


def mlp_size(hidden: int, obs_dim: int = OBS_DIM) -> int:
    """Number of weights of :class:`MLPPolicy` with ``hidden`` units."""
    return obs_dim * hidden + hidden + hidden * ACTION_DIM + ACTION_DIM


def gaussian_mlp_size(hidden: int, obs_dim: int = OBS_DIM) -> int:
    """Number of weights of :class:`GaussianMLPPolicy` with two layers of ``hidden`` units."""
    return obs_dim * hidden + hidden + hidden * hidden + hidden + hidden * 2 * ACTION_DIM + 2 * ACTION_DIM


def _normaliser(obs_mean, obs_std) -> tuple[np.ndarray | None, np.ndarray | None]:
    if obs_mean is None:
        return None, None
    mean = np.asarray(obs_mean, dtype=np.float64)
    inv = 1.0 / np.asarray(obs_std, dtype=np.float64)
    if mean.shape != (OBS_DIM,) or inv.shape != (OBS_DIM,):
        raise ValueError(f"obs_mean and obs_std must have {OBS_DIM} entries")
    return mean, inv


class LinearPolicy(Policy):
    """a = tanh(M s' + c), s' = (s - obs_mean) / obs_std when given; weights [M (2, inputs), c].
    ``parity`` appends the frame's parity (+1 even, -1 odd) to s', as :class:`MLPPolicy` does."""

    kind = "linear"

    def __init__(self, weights: list[float] | np.ndarray, obs_mean: list[float] | None = None,
                 obs_std: list[float] | None = None, parity: bool = False):
        w = np.asarray(weights, dtype=np.float64)
        self.parity = bool(parity)
        n_in = OBS_DIM + int(self.parity)
        n = ACTION_DIM * (n_in + 1)
        if w.shape != (n,):
            raise ValueError(f"a linear policy of {n_in} inputs has {n} weights, got shape {w.shape}")
        self.m = w[: ACTION_DIM * n_in].reshape(ACTION_DIM, n_in)
        self.c = w[ACTION_DIM * n_in :]
        self.mean, self.inv_std = _normaliser(obs_mean, obs_std)
        self.k = 0

    def reset(self, rng: np.random.Generator) -> None:
        self.k = 0

    def act(self, obs: np.ndarray) -> np.ndarray:
        if self.mean is not None:
            obs = (obs - self.mean) * self.inv_std
        if self.parity:
            obs = np.append(obs, 1.0 - 2.0 * (self.k & 1))
            self.k += 1
        return np.tanh(self.m @ obs + self.c)


class MLPPolicy(Policy):
    """a = tanh(W2 tanh(W1 s' + b1) + b2), weights packed as [W1 (hidden, inputs), b1, W2 (2, hidden), b2];
    s' = (s - obs_mean) / obs_std when given.

    ``parity``: the network also sees the frame's parity, +1 on the episode's even frames and -1 on
    its odd ones, as one more input after the observation (W1 then has ``OBS_DIM + 1`` columns). A
    network of smooth observations alone cannot alternate at the lane rate; with the parity input,
    its weight on it is the amplitude of a lane-rate square wave.
    """

    kind = "mlp"

    def __init__(self, weights: list[float] | np.ndarray, hidden: int = 16, obs_mean: list[float] | None = None,
                 obs_std: list[float] | None = None, parity: bool = False):
        self.mean, self.inv_std = _normaliser(obs_mean, obs_std)
        self.parity = bool(parity)
        n_in = OBS_DIM + int(self.parity)
        w = np.asarray(weights, dtype=np.float64)
        n = mlp_size(hidden, n_in)
        if w.shape != (n,):
            raise ValueError(f"an MLP with {hidden} hidden units and {n_in} inputs has {n} weights, got shape {w.shape}")
        i = 0
        self.w1 = w[i : i + hidden * n_in].reshape(hidden, n_in)
        i += hidden * n_in
        self.b1 = w[i : i + hidden]
        i += hidden
        self.w2 = w[i : i + ACTION_DIM * hidden].reshape(ACTION_DIM, hidden)
        i += ACTION_DIM * hidden
        self.b2 = w[i:]
        self.k = 0

    def reset(self, rng: np.random.Generator) -> None:
        self.k = 0

    def act(self, obs: np.ndarray) -> np.ndarray:
        if self.mean is not None:
            obs = (obs - self.mean) * self.inv_std
        if self.parity:
            obs = np.append(obs, 1.0 - 2.0 * (self.k & 1))
            self.k += 1
        return np.tanh(self.w2 @ np.tanh(self.w1 @ obs + self.b1) + self.b2)


class GaussianMLPPolicy(Policy):
    """a = tanh(mu + sigma eps), (mu, raw) = W3 relu(W2 relu(W1 s + b1) + b2) + b3, eps ~ N(0, I).

    log sigma = LOG_STD_MIN + (LOG_STD_MAX - LOG_STD_MIN) (tanh(raw) + 1) / 2. Weights packed as
    [W1 (hidden, obs), b1, W2 (hidden, hidden), b2, W3 (4, hidden), b3] (rows 0-1 of W3: the mean,
    rows 2-3: the raw log-std), the layout of ``ast_toolkit.agents.sac.Actor``. ``deterministic``
    flies the mean action. eps is drawn from the generator :meth:`reset` gives (the episode's).
    """

    kind = "gaussian_mlp"

    def __init__(self, weights: list[float] | np.ndarray, hidden: int = 16, deterministic: bool = False):
        w = np.asarray(weights, dtype=np.float64)
        n = gaussian_mlp_size(hidden)
        if w.shape != (n,):
            raise ValueError(f"a Gaussian actor with 2x{hidden} hidden units has {n} weights, got shape {w.shape}")
        sizes = [(hidden, OBS_DIM), (hidden,), (hidden, hidden), (hidden,), (2 * ACTION_DIM, hidden),
                 (2 * ACTION_DIM,)]
        parts, i = [], 0
        for shape in sizes:
            k = int(np.prod(shape))
            parts.append(w[i : i + k].reshape(shape))
            i += k
        self.w1, self.b1, self.w2, self.b2, self.w3, self.b3 = parts
        self.deterministic = deterministic
        self.rng = np.random.default_rng(0)

    def reset(self, rng: np.random.Generator) -> None:
        self.rng = rng

    def distribution(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mean (2,) and standard deviation (2,) of the pre-squash Gaussian at ``obs``."""
        h = np.maximum(self.w2 @ np.maximum(self.w1 @ obs + self.b1, 0.0) + self.b2, 0.0)
        out = self.w3 @ h + self.b3
        log_std = LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (np.tanh(out[ACTION_DIM:]) + 1.0)
        return out[:ACTION_DIM], np.exp(log_std)

    def act(self, obs: np.ndarray) -> np.ndarray:
        mean, std = self.distribution(obs)
        if self.deterministic:
            return np.tanh(mean)
        return np.tanh(mean + std * self.rng.standard_normal(ACTION_DIM))


def _frequencies(harmonics: int, f_min_hz: float, f_max_hz: float) -> np.ndarray:
    if harmonics == 1:
        return np.array([f_min_hz])
    return np.geomspace(f_min_hz, f_max_hz, harmonics)


class FourierPolicy(Policy):
    """Open-loop u(t) and delay(t) from Fourier coefficients (see the module docstring).

    ``coefficients`` = [c0_u, a_u (harmonics), b_u (harmonics), c0_d, a_d, b_d]. ``f_max_hz`` None
    is :func:`~ast_toolkit.policies.base.top_frequency_hz` of ``frame_s`` (45 Hz at 10 ms, 22.5 Hz at
    20 ms); frequencies are in Hz, ``frame_s`` in s.

    Raises:
        ValueError: wrong number of coefficients, or a frequency at or above the frame's Nyquist.
    """

    kind = "fourier"

    def __init__(self, coefficients: list[float] | np.ndarray, harmonics: int = 4, f_min_hz: float = 0.2,
                 f_max_hz: float | None = None, frame_s: float = DEFAULT_FRAME_S):
        c = np.asarray(coefficients, dtype=np.float64)
        n = 2 * (1 + 2 * harmonics)
        if c.shape != (n,):
            raise ValueError(f"a Fourier signal with {harmonics} harmonics has {n} coefficients, got {c.shape}")
        f_max = top_frequency_hz(frame_s) if f_max_hz is None else f_max_hz
        check_below_nyquist("f_min_hz", f_min_hz, frame_s)
        check_below_nyquist("f_max_hz", f_max, frame_s)
        self.c = c.reshape(2, 1 + 2 * harmonics)
        self.f_hz = _frequencies(harmonics, f_min_hz, f_max)
        self.omega = 2.0 * math.pi * self.f_hz
        self.harmonics = harmonics
        self.frame_s = frame_s
        self.k = 0

    def reset(self, rng: np.random.Generator) -> None:
        self.k = 0

    def act(self, obs: np.ndarray) -> np.ndarray:
        t = self.k * self.frame_s
        self.k += 1
        basis = np.concatenate(([1.0], np.sin(self.omega * t), np.cos(self.omega * t)))
        return np.tanh(self.c @ basis)


#: The bottom of the tone's frequency range, Hz.
TONE_F_MIN_HZ = 0.1


class TonePolicy(Policy):
    """u = amplitude sin(2 pi f t) with a fixed delay; ``frequency`` in [-1, 1] maps log-linearly
    onto f from 0.1 Hz to ``f_max_hz`` (None: :func:`~ast_toolkit.policies.base.top_frequency_hz` of
    ``frame_s``, 45 Hz at 10 ms, 22.5 Hz at 20 ms).

    ``legacy_mapping`` is set only by :func:`~ast_toolkit.policies.base.policy_from_spec` for specs saved
    before the range followed the frame (they have no ``f_max_hz``): f = 10^(0.35 + 1.35 frequency)
    Hz, 0.1 to 50.1 Hz at the 10 ms frame they were made for, so those traces replay exactly.

    Raises:
        ValueError: ``f_max_hz`` at or above the frame's Nyquist frequency.
    """

    kind = "tone"

    def __init__(self, amplitude: float = 1.0, frequency: float = 0.0, delay: float = 1.0,
                 frame_s: float = DEFAULT_FRAME_S, f_max_hz: float | None = None, legacy_mapping: bool = False):
        self.amplitude = float(np.clip(amplitude, -1.0, 1.0))
        x = float(np.clip(frequency, -1.0, 1.0))
        if legacy_mapping:
            self.f_hz = 10.0 ** (0.35 + 1.35 * x)
        else:
            f_max = top_frequency_hz(frame_s) if f_max_hz is None else f_max_hz
            check_below_nyquist("f_max_hz", f_max, frame_s)
            self.f_hz = TONE_F_MIN_HZ * (f_max / TONE_F_MIN_HZ) ** (0.5 * (x + 1.0))
        self.delay = float(np.clip(delay, -1.0, 1.0))
        self.frame_s = frame_s
        self.k = 0

    def reset(self, rng: np.random.Generator) -> None:
        self.k = 0

    def act(self, obs: np.ndarray) -> np.ndarray:
        t = self.k * self.frame_s
        self.k += 1
        return np.array([self.amplitude * math.sin(2.0 * math.pi * self.f_hz * t), self.delay])


@dataclass(frozen=True)
class Parameterisation:
    """How a flat parameter vector becomes a policy.

    Attributes:
        name: the name scenario files use (``campaign.policy``).
        dim: length of theta.
        make: (theta (dim,), **extra) -> policy; ``extra`` are a candidate's settings beside theta
            (e.g. ``obs_mean`` / ``obs_std`` of a normalised policy).
        init_scale: a natural standard deviation for initial populations.
        bounded: theta lives in [-1, 1]^dim (grid search needs a bounded space).
        hidden: units per hidden layer of a network parameterisation (0 for the signals).
        sub: of the ``portfolio`` parameterisation only: ``sub(name)`` is the parameterisation
            ``name`` with the same size settings (its arms search those); None for the others.
        parity: a closed-loop network that also sees the frame's parity (:class:`MLPPolicy`).
    """

    name: str
    dim: int
    make: Callable[..., Policy]
    init_scale: float
    bounded: bool = False
    hidden: int = 0
    sub: Callable[[str], Parameterisation] | None = None
    parity: bool = False

    @property
    def label(self) -> str:
        """The name as run folders and reports show it: ``mlp + parity`` with the parity input."""
        return f"{self.name} + parity" if self.parity else self.name


def parameterisation(name: str, hidden: int = 16, harmonics: int = 4,
                     frame_s: float = DEFAULT_FRAME_S, parity: bool = False) -> Parameterisation:
    """The parameterisation ``name`` (one of :data:`PARAMETERISATIONS`) with its size settings.

    Args:
        name: the parameterisation.
        hidden: units per hidden layer (networks).
        harmonics: frequencies of ``fourier``.
        frame_s: the scenario's frame period (``fcc.frame_s``), s: the signals' clock and the
            Nyquist limit of their frequencies.
        parity: the closed-loop networks (``mlp``, ``linear``) also see the frame's parity
            (:class:`MLPPolicy`); the other parameterisations ignore it.
    """
    f_top = top_frequency_hz(frame_s)  # passed explicitly, so every spec says its range
    if name == "mlp":
        return Parameterisation("mlp", mlp_size(hidden, OBS_DIM + int(parity)),
                                lambda th, **kw: MLPPolicy(th, hidden=hidden, parity=parity, **kw), 0.3, hidden=hidden,
                                parity=parity)
    if name == "gaussian_mlp":
        return Parameterisation("gaussian_mlp", gaussian_mlp_size(hidden),
                                lambda th, **kw: _gaussian_or_given(th, hidden, **kw), 0.1, hidden=hidden)
    if name == "linear":
        return Parameterisation("linear", ACTION_DIM * (OBS_DIM + int(parity) + 1),
                                lambda th, **kw: LinearPolicy(th, parity=parity, **kw), 0.3, parity=parity)
    if name == "fourier":
        return Parameterisation(
            "fourier", 2 * (1 + 2 * harmonics), lambda th, **kw: FourierPolicy(th, harmonics=harmonics, f_max_hz=f_top,
                                                                      frame_s=frame_s), 0.1
        )
    if name == "tone":
        return Parameterisation("tone", 3, lambda th, **kw: TonePolicy(*(float(x) for x in th), frame_s=frame_s,
                                                                     f_max_hz=f_top),
                                0.5, bounded=True)
    if name == "event":
        return Parameterisation("event", EVENT_DIM, lambda th, **kw: event_policy(th, frame_s=frame_s), 0.5,
                                bounded=True)
    if name in FAMILY_DIMS:  # the input families (ast_toolkit.policies.families)
        return Parameterisation(name, FAMILY_DIMS[name], lambda th, **kw: family_policy(name, th, frame_s=frame_s), 0.5,
                                bounded=True)
    if name == "battery":  # the scripted attacks engineers fly first, by number (ast_toolkit.policies.battery)
        return Parameterisation("battery", 1, lambda th, **kw: battery_policy(th, frame_s=frame_s), 0.5, bounded=True)
    if name == "branch":  # the branching search's chains of segments (ast_toolkit.policies.branch)
        return Parameterisation("branch", len(SEGMENT_SHAPE), lambda th, **kw: branch_policy(th, frame_s, **kw), 0.5,
                                bounded=True)
    if name == "portfolio":  # the portfolio attacker's arms, each on its own parameterisation
        return _portfolio(hidden, harmonics, frame_s, parity)
    raise ValueError(f"unknown parameterisation {name!r}; allowed: {', '.join(PARAMETERISATIONS)}")


def _portfolio(hidden: int, harmonics: int, frame_s: float, parity: bool = False) -> Parameterisation:
    """The ``portfolio`` parameterisation: a candidate names the parameterisation of its theta in its
    extra ``space`` (``make(theta, space="fourier")``); ``sub(name)`` gives that parameterisation."""
    spaces: dict[str, Parameterisation] = {}

    def sub(name: str) -> Parameterisation:
        if name == "portfolio":
            raise ValueError("a portfolio's arm cannot itself be a portfolio")
        if name not in spaces:
            spaces[name] = parameterisation(name, hidden=hidden, harmonics=harmonics, frame_s=frame_s, parity=parity)
        return spaces[name]

    def make(theta: np.ndarray, space: str, **extra) -> Policy:
        return sub(space).make(theta, **extra)

    return Parameterisation("portfolio", 0, make, 0.0, sub=sub, hidden=hidden)


def _gaussian_or_given(theta: np.ndarray, hidden: int, policy: dict | None = None,
                       deterministic: bool = False) -> Policy:
    """The Gaussian actor of ``theta``, or, when a candidate carries one, the policy of the spec
    ``policy`` (the RAMP attackers ask for nominal episodes this way)."""
    if policy is not None:
        return policy_from_spec(policy)
    return GaussianMLPPolicy(theta, hidden=hidden, deterministic=deterministic)


PARAMETERISATIONS = ("mlp", "linear", "fourier", "tone", "gaussian_mlp", "event", "square", "pulse", "m3211",
                     "piecewise", "battery", "branch", "portfolio")
