"""An episode's row of episodes.csv: what the campaign records of each episode it flew (its
results, oracles, behaviour descriptors, trip facts and root cause, requirement verdicts), and why
an invalid one is invalid."""

from __future__ import annotations

from typing import Any

import numpy as np

from ast_toolkit.contract import ORACLES
from ast_toolkit.evaluation.base import Outcome
from ast_toolkit.measures.behaviour import DESCRIPTORS
from ast_toolkit.measures.facts import episode_fact_row
from ast_toolkit.measures.mechanism import attribution_row
from ast_toolkit.measures.objectives import sustained_d
from ast_toolkit.requirements import Verdict, verdict_row
from ast_toolkit.runfolder import fmt
from ast_toolkit.scenario import Scenario


def invalid_reason(outcome: Outcome) -> str | None:
    """Why ``outcome`` is invalid (the sim_fault's ``reason``, or ``rollout_error``), None when valid."""
    ep = outcome.episode
    if ep is None:
        return "rollout_error"
    fault = ep.oracles["sim_fault"]
    if fault is None:
        return None
    return str(fault.evidence.get("reason") or "sim_fault")


def invalid_frame(outcome: Outcome) -> int | None:
    """The frame of the sim_fault of ``outcome`` (from its evidence), None when unknown or valid."""
    ep = outcome.episode
    fault = None if ep is None else ep.oracles["sim_fault"]
    frame = None if fault is None else fault.evidence.get("frame")
    return None if frame is None else int(frame)


def episode_row(sc: Scenario, columns: tuple[str, ...], requirement_names: tuple[str, ...] | list[str], gen: int,
                o: Outcome, fit: float | None, desc: np.ndarray | None, trace: str | None,
                verdicts: list[Verdict] | None = None) -> dict[str, str]:
    """The row of episode ``o`` (generation ``gen``, fitness ``fit``, None when invalid; behaviour
    descriptors ``desc``; ``trace`` its trace's relative path or None), as text cells of ``columns``."""
    ep = o.episode
    row: dict[str, Any] = {"episode": o.index, "generation": gen, "seed": o.seed, "fitness": fit,
                           "valid": bool(ep is not None and ep.valid), "error": o.error or "",
                           "trace": trace, "invalid_reason": invalid_reason(o), "invalid_frame": invalid_frame(o)}
    if ep is not None:
        row.update({
            "return": ep.total_return, "max_d_deg": ep.max_d_deg,
            "sustained_d_deg": sustained_d(ep["d_deg"], sc.monitor.confirm_frames),
            "max_d_time_s": ep.max_d_time_s, "duration_s": ep.duration_s, "end_reason": ep.end_reason,
            "touchdown_sink_fps": ep.touchdown["sink_fps"] if ep.touchdown else None, "bounces": ep.bounces,
        })
        for name in ORACLES:
            row[f"{name}_s"] = ep.oracles[name].time_s if ep.oracles[name] else None
        if desc is not None:  # an invalid episode has no behaviour descriptors
            row.update(zip(DESCRIPTORS, (float(x) for x in desc), strict=True))
        trip = ep.oracles["monitor_trip"]
        trip_s = None if trip is None else trip.time_s
        row.update(episode_fact_row(ep.__getitem__, trip_s, sc))
        # The trip's root cause, for a valid episode (an invalid one is no finding).
        row.update(attribution_row(ep.__getitem__, trip_s if ep.valid else None, sc, ep.trim_elevator_deg))
    row.update(verdict_row(requirement_names, verdicts))
    return {k: fmt(row.get(k)) for k in columns}
