"""What an adversary is to the simulator: a policy from observations to actions.

A policy sees the scaled observation of :mod:`ast_toolkit.contract` (see ``OBSERVATION``) once per
frame and returns an action in [-1, 1]^2: ``u`` (the pitch-rate set-point) and the MON sampling
delay. :meth:`Policy.reset` is called at the start of each episode with a generator seeded from the
episode seed, so a stochastic policy is reproducible.

Every policy is also *data*: :meth:`Policy.spec` gives ``{"kind": ..., "params": {...}}`` made of
JSON numbers, strings, lists and dicts only (the constructor's arguments, defaults included), and
:func:`policy_from_spec` builds the same policy again from it. Traces and checkpoints store specs,
never pickles. A class takes part by setting ``kind`` and is then found through :data:`POLICIES`;
the modules of :mod:`ast_toolkit.policies` define every kind, and the package imports them all, so
the registry is full whenever this module is importable.

Policies of time (the scripted attacks, ``fourier``, ``tone``) take the scenario's frame period
``frame_s``; a spec without it is read as the 10 ms frame (:data:`DEFAULT_FRAME_S`), which every
spec saved before the frame was passed through was made for. Their frequencies stay below the
frame's Nyquist frequency (:func:`check_below_nyquist`).
"""

from __future__ import annotations

import functools
import inspect
from typing import Any, ClassVar

import numpy as np

from ast_toolkit.fileio import to_json

#: Policy classes by ``kind`` (filled as the classes are defined; see :func:`policy_from_spec`).
POLICIES: dict[str, type[Policy]] = {}

#: The frame period of policies whose spec does not say (every spec saved before ``frame_s`` was
#: passed from the scenario was made for the 10 ms frame), s.
DEFAULT_FRAME_S = 0.01

#: The highest frequency the signal policies use by default, Hz: 45 Hz, or 0.9 x the frame's
#: Nyquist frequency where that is lower (22.5 Hz at a 20 ms frame); see :func:`top_frequency_hz`.
TOP_FREQUENCY_HZ = 45.0


def nyquist_hz(frame_s: float) -> float:
    """The Nyquist frequency of a signal sampled once per frame of ``frame_s`` s, Hz."""
    return 0.5 / frame_s


def top_frequency_hz(frame_s: float) -> float:
    """The top of the signal policies' default frequency range at a frame of ``frame_s`` s, Hz:
    ``min(45, 0.9 * nyquist_hz(frame_s))`` (45 Hz at 5 and 10 ms, 22.5 Hz at 20 ms)."""
    return min(TOP_FREQUENCY_HZ, 0.9 * nyquist_hz(frame_s))


def check_below_nyquist(name: str, f_hz: float, frame_s: float) -> None:
    """Raise ValueError unless 0 < ``f_hz`` < the Nyquist frequency of ``frame_s``.

    A frequency at or above it would alias: sampled once per frame, it is indistinguishable from
    a lower one (at Nyquist exactly, a sine sampled at its zero crossings is zero).
    """
    if not 0.0 < f_hz < nyquist_hz(frame_s):
        raise ValueError(f"{name} = {f_hz:g} Hz: must be above 0 and below the Nyquist frequency "
                         f"{nyquist_hz(frame_s):g} Hz of the {frame_s:g} s frame")


class PolicySpecError(ValueError):
    """A policy spec that does not describe a known policy."""


class Policy:
    """Base class: override :meth:`act`; override :meth:`reset` for per-episode state.

    The arguments each ``__init__`` in the class hierarchy received (with their defaults) are
    recorded, so that :meth:`spec` describes the policy completely.
    """

    kind: ClassVar[str] = ""

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        if cls.kind:
            POLICIES[cls.kind] = cls
        init = cls.__dict__.get("__init__")
        if init is None:
            return
        sig = inspect.signature(init)

        @functools.wraps(init)
        def recording_init(self, *args, **kw):
            bound = sig.bind(self, *args, **kw)
            bound.apply_defaults()
            record = self.__dict__.setdefault("_init_args", {})
            for name, param in sig.parameters.items():
                if name == "self":
                    continue
                if param.kind is inspect.Parameter.VAR_KEYWORD:
                    continue  # passed on to the parent's __init__, recorded there
                if param.kind is inspect.Parameter.VAR_POSITIONAL:
                    raise TypeError(f"{cls.__name__}: *args cannot be recorded in a policy spec")
                record.setdefault(name, to_json(bound.arguments[name]))
            init(self, *args, **kw)

        cls.__init__ = recording_init

    def reset(self, rng: np.random.Generator) -> None:  # noqa: B027  (optional hook)
        """Start an episode; ``rng`` is this episode's generator."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        """(obs_dim,) scaled observation -> (2,) action in [-1, 1]."""
        raise NotImplementedError

    def spec(self) -> dict[str, Any]:
        """``{"kind", "params"}``: JSON data from which :func:`policy_from_spec` rebuilds this policy."""
        if not type(self).kind:
            raise PolicySpecError(f"{type(self).__name__} has no kind: it cannot be saved")
        return {"kind": type(self).kind, "params": dict(self.__dict__.get("_init_args", {}))}


def policy_from_spec(spec: Any) -> Policy:
    """The policy that ``spec`` (from :meth:`Policy.spec`) describes.

    Raises:
        PolicySpecError: unknown kind, or parameters the kind does not take.
    """
    if not isinstance(spec, dict) or not isinstance(spec.get("kind"), str) or not isinstance(
        spec.get("params", {}), dict
    ):
        raise PolicySpecError('a policy spec is {"kind": str, "params": {...}}')
    kind = spec["kind"]
    if kind not in POLICIES:
        raise PolicySpecError(f"unknown policy kind {kind!r}; allowed: {', '.join(sorted(POLICIES))}")
    params = dict(spec.get("params", {}))
    if kind == "tone" and "f_max_hz" not in params:
        # Saved before the tone's range followed the frame: its frequency mapping of then.
        params["legacy_mapping"] = True
    try:
        return POLICIES[kind](**params)
    except (TypeError, ValueError) as exc:
        raise PolicySpecError(f"policy kind {kind!r}: {exc}") from None

