"""What a root-cause attribution is: the factors, their shares, the ranking and the mechanism named.

Shared by the two replays of a trip (:mod:`ast_toolkit.measures.attribution`, the built-in law's;
:mod:`ast_toolkit.measures.law_attribution`, any law behind the lane-law contract): a factor's
:class:`Cause` and its share of d, the ranking with its tie rule (:func:`rank`), the mechanism a top
cause names (:func:`mechanism_of`), the trip's window (:func:`trip_window`) and the one-line text
(:func:`finish`). The method is :mod:`ast_toolkit.measures.attribution`'s docstring.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ast_toolkit.lanes import lane_laws
from ast_toolkit.scenario import Scenario

BOUNCE = "landing bounce / mode mismatch"
HIGH_FREQUENCY = "high-frequency input"
INTEGRATOR = "integrator drift"
OTHER = "other"
#: The prefix of a parameter factor's mechanism: ``dissimilar lanes: <name>``.
DISSIMILAR = "dissimilar lanes"

#: A top cause removing less than this share of d names no mechanism (``other``).
MIN_SHARE = 0.25
#: Factors within this share of the largest are a near tie, broken by causal order.
TIE_SHARE = 0.10
#: The proximate factors, in causal order (the parameter factors come before all of them).
FACTORS = ("sample:wow", "sample:u", "sample:q", "modes", "state:integrator")
#: The proximate factors for lanes behind the contract only, in causal order (``state:lane``, a
#: lane's whole state, in place of the built-in law's integrator).
LAW_FACTORS = ("sample:wow", "sample:u", "sample:q", "modes", "state:lane")
#: Causes the one-line text names at most.
TEXT_CAUSES = 3

#: A lane's samples, as the episode columns name them (``<lane>_<sample>``).
SAMPLES = ("u_dps", "q_dps", "ra_ft", "strut_ft")


class ReplayMismatch(ValueError):
    """Re-running a lane on its recorded samples does not give its recorded orders: the episode's
    columns do not belong to this scenario (another lane law or parameters, or an altered column)."""


@dataclass(frozen=True)
class Cause:
    """One factor's counterfactual.

    Attributes:
        key: the factor (``sample:u``, ``sample:q``, ``sample:wow``, ``state:integrator``,
            ``modes``, ``param:<name>``).
        share: the fraction of d over the window it removes, in [0, 1].
        label: what differed, in words, with the share (``MON rate_limit_dps 150 vs COM 2000: 81 %
            of d``).
        frames: the window's frames on which the factor differed between the lanes (a parameter,
            an integrator state: every frame of the window).
    """

    key: str
    share: float
    label: str
    frames: int


@dataclass(frozen=True)
class Attribution:
    """The trip's causes, ranked (see the module docstring).

    Attributes:
        causes: every factor, the top cause first, then by share.
        mechanism: the top cause's mechanism name.
        cause: the top cause's key.
        text: one line, the top causes with their shares.
        window: (first, last) frame index of the window.
        d_sum_deg: the sum of d over the window, deg.
        skipped: each factor that could not be evaluated -> why (what the lanes' laws cannot do);
            empty for the built-in law, which can do all.
    """

    causes: tuple[Cause, ...]
    mechanism: str
    cause: str
    text: str
    window: tuple[int, int]
    d_sum_deg: float
    skipped: dict[str, str] = field(default_factory=dict)


def mechanism_of(key: str, share: float = 1.0) -> str:
    """The mechanism a top cause ``key`` with ``share`` names."""
    if share < MIN_SHARE:
        return OTHER
    if key.startswith("param:"):
        return f"{DISSIMILAR}: {key.split(':', 1)[1]}"
    return {"sample:u": HIGH_FREQUENCY, "sample:q": HIGH_FREQUENCY, "state:integrator": INTEGRATOR,
            "state:lane": INTEGRATOR, "modes": BOUNCE, "sample:wow": BOUNCE}.get(key, OTHER)


def _causal_rank(key: str) -> int:
    return -1 if key.startswith("param:") else (*FACTORS, "state:lane").index(key)


def rank(causes: Sequence[Cause]) -> list[Cause]:
    """The causes in ranking order: the top cause (the causally earliest within :data:`TIE_SHARE`
    of the largest share), then the others by share (causal order on equal shares)."""
    by_share = sorted(causes, key=lambda c: (-c.share, _causal_rank(c.key)))
    if not by_share:
        return []
    near = [c for c in by_share if c.share >= by_share[0].share - TIE_SHARE]
    top = min(near, key=lambda c: _causal_rank(c.key))
    return [top] + [c for c in by_share if c is not top]


def finish(causes: list[Cause], window: tuple[int, int], total: float,
            skipped: dict[str, str] | None = None) -> Attribution:
    """The attribution of ``causes``: ranked, the mechanism and the text of the top ones (with the
    factors not evaluated, when some were not)."""
    ranked = tuple(rank(causes))
    top = ranked[0]
    mechanism = mechanism_of(top.key, top.share)
    named = [c for c in ranked[:TEXT_CAUSES] if c is top or c.share >= MIN_SHARE]
    text = "; ".join(c.label for c in named)
    if top.share < MIN_SHARE:
        text = f"no single factor removes {100 * MIN_SHARE:.0f} % of d (largest: {top.label})"
    if skipped:
        text += " (not evaluated: " + ", ".join(sorted(k for k in skipped if k != "param:*")
                                               + (["parameters"] if "param:*" in skipped else [])) + ")"
    return Attribution(ranked, mechanism, top.key, text, window, total, dict(skipped or {}))


# -- the window and the text ------------------------------------------------------------------------


def _air_debounce(scenario: Scenario, lane: str) -> int:
    """The lane's ``air_debounce_frames``: the built-in law's, or a declared parameter of that name,
    else ``[fcc.lane]``'s."""
    fcc = scenario.fcc
    if getattr(fcc, lane).builtin:
        return fcc.lane_params(lane).air_debounce_frames
    value = lane_laws(scenario)[lane].parameters.get("air_debounce_frames")
    if isinstance(value, (int, float)) and not isinstance(value, bool) and 1 <= value <= 10_000:
        return int(value)
    return fcc.lane.air_debounce_frames


def trip_window(com_mode: np.ndarray, mon_mode: np.ndarray, trip_frame: int, scenario: Scenario) -> tuple[int, int]:
    """The (first, last) frames of the trip's window (:mod:`ast_toolkit.measures.attribution`, step 2). Frames where a lane
    does not expose its mode (NaN) never differ."""
    base = max(_air_debounce(scenario, "com"), _air_debounce(scenario, "mon"))
    first = max(1, trip_frame - base - scenario.monitor.confirm_frames + 1)
    cm, mm = com_mode[: trip_frame + 1], mon_mode[: trip_frame + 1]
    differ = (cm != mm) & ~(np.isnan(cm) | np.isnan(mm))
    inside = np.flatnonzero(differ[first:])
    if inside.size:
        k = first + int(inside[0])
        while k > 1 and differ[k - 1]:
            k -= 1
        first = k
    return first, trip_frame


def pct(share: float) -> str:
    return f"{100.0 * share:.0f} % of d"


def fmt(v: float) -> str:
    return f"{v:g}"
