"""What a campaign has counted after its last completed generation, and its checkpoint.

``checkpoint.json`` holds the :class:`CampaignState`, the trace choice's state
(:class:`~ast_toolkit.campaign.trace_choice.TraceChoice`) and the attacker's state, after the
generation it names; ``--resume`` restores all three from it. The run.json counts are the same
counts (:meth:`CampaignState.run_counts`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from ast_toolkit.campaign.trace_choice import TraceChoice


@dataclass
class CampaignState:
    """The counters of a campaign (all of the episodes flown so far)."""

    next_index: int = 0
    """the index of the next candidate (candidates flown so far)"""
    episodes_used: int = 0
    """episodes that count against the budget (every episode flown, valid or not)"""
    sim_seconds_used: float = 0.0
    """simulated seconds flown, s"""
    trips: int = 0
    """valid episodes in which the monitor tripped"""
    failures: int = 0
    """valid episodes in which any failure oracle fired"""
    best_max_d: float = 0.0
    """the largest d of a valid episode, deg"""
    first_trip: dict[str, Any] | None = None
    """the first trip: episode, episodes and simulated seconds up to it, its time in the episode"""
    best: list[dict[str, Any]] = field(default_factory=list)
    """the best candidates (best.json)"""
    invalid_streak: int = 0
    """generations in a row with more than half of their episodes invalid"""
    streak_reasons: dict[str, int] = field(default_factory=dict)
    """their invalid episodes by reason"""
    history_lines: int = 0
    """lines of history.jsonl the checkpoint covers"""

    def checkpoint(self, generation: int, traces: TraceChoice, agent_state: dict[str, Any]) -> dict[str, Any]:
        """checkpoint.json's content after ``generation`` generations (its keys in their written order)."""
        ckpt = {
            "generation": generation,
            "next_index": self.next_index,
            "episodes_used": self.episodes_used,
            "sim_seconds_used": self.sim_seconds_used,
            "trips": self.trips,
            "failures": self.failures,
            "failure_traces": traces.failure_traces,
            "traced_kinds": traces.traced_kinds,
            "trace_record": traces.record_or_none,
            "best_max_d": self.best_max_d,
            "first_trip": self.first_trip,
            "best": self.best,
            "record_traces": traces.record_traces,
            "invalid_streak": self.invalid_streak,
            "streak_reasons": self.streak_reasons,
            "history_lines": self.history_lines,
            "agent": agent_state,
        }
        if traces.group_records:  # only attackers that group their candidates have them
            ckpt["group_records"] = traces.group_records
        return ckpt

    @classmethod
    def from_checkpoint(cls, ckpt: dict[str, Any]) -> CampaignState:
        """The counters of a checkpoint (KeyError, TypeError or ValueError when one is missing or
        of the wrong type); ``invalid_streak``, ``streak_reasons`` and ``history_lines`` default to
        none, as in checkpoints written before they were kept."""
        return cls(
            next_index=int(ckpt["next_index"]),
            episodes_used=int(ckpt["episodes_used"]),
            sim_seconds_used=float(ckpt["sim_seconds_used"]),
            trips=int(ckpt["trips"]),
            failures=int(ckpt["failures"]),
            best_max_d=float(ckpt["best_max_d"]),
            first_trip=ckpt["first_trip"],
            best=ckpt["best"],
            invalid_streak=int(ckpt.get("invalid_streak", 0)),
            streak_reasons={str(k): int(v) for k, v in ckpt.get("streak_reasons", {}).items()},
            history_lines=int(ckpt.get("history_lines", 0)),
        )

    def update_best(self, candidates: list, specs: list[dict[str, Any]], fitness: list[float | None],
                    outcomes: list, keep: int = 10) -> None:
        """Add a generation's valid candidates to :attr:`best` and keep the ``keep`` best, then the
        best of each candidate group not among them (best.json)."""
        for cand, spec, f, o in zip(candidates, specs, fitness, outcomes, strict=True):
            if f is None:
                continue
            entry = {"episode": o.index, "seed": o.seed, "fitness": f, "theta": cand.theta.tolist(),
                     "policy": spec, "failures": o.episode.failures}
            if cand.group is not None:
                entry["group"] = cand.group
            self.best.append(entry)
        self.best.sort(key=lambda b: (-b["fitness"], b["episode"]))
        kept, groups = self.best[:keep], {b.get("group") for b in self.best[:keep]}
        for b in self.best[keep:]:
            if b.get("group") is not None and b["group"] not in groups:
                kept.append(b)
                groups.add(b["group"])
        self.best = kept

    def run_counts(self) -> dict[str, Any]:
        """run.json's episodes, sim_seconds, trips and failures, in the order run.json writes them."""
        return {"episodes": self.episodes_used, "sim_seconds": self.sim_seconds_used, "trips": self.trips,
                "failures": self.failures}
