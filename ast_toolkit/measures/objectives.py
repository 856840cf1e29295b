"""Campaign objectives: the fitness of an episode, higher is more of an attack (``campaign.objective``)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ast_toolkit.contract import Episode
from ast_toolkit.requirements import Requirements, robustness_fitness
from ast_toolkit.scenario import Scenario


def sustained_d(d_deg: np.ndarray, frames: int) -> float:
    """The largest d held for ``frames`` consecutive frames: max over k of min(d[k-frames+1 .. k])."""
    if d_deg.size < frames:
        return 0.0
    return float(np.lib.stride_tricks.sliding_window_view(d_deg, frames).min(axis=1).max())


#: Fitness functions by name: (episode, scenario) -> float, higher is more of an attack.
OBJECTIVES: dict[str, Callable[[Episode, Scenario], float]] = {
    "sustained_d": lambda ep, sc: sustained_d(ep["d_deg"], sc.monitor.confirm_frames),
    "return": lambda ep, sc: ep.total_return,
    "max_d": lambda ep, sc: ep.max_d_deg,
    "trip": lambda ep, sc: 1.0 if ep.oracles["monitor_trip"] else 0.0,
    # Minus the robustness of the scenario's requirements (the campaign reuses the verdicts it keeps).
    "robustness": lambda ep, sc: robustness_fitness(Requirements(sc.requirement_specs()).evaluate_episode(ep),
                                                    sc.campaign.requirement),
}
