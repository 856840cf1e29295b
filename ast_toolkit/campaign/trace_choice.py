"""Which episodes of a generation a campaign saves as traces, and the counters that choice keeps.

Failures first (at most ``campaign.max_failure_traces`` in a campaign; with ``failure_traces =
"distinct"`` one per kind: the oracles fired and the coverage cell), then the generation's best
``campaign.traces_per_generation`` (with ``trace_records_only``, only records), then each
candidate group's best by the same rule against that group's own record; record traces at most
``campaign.max_record_traces`` in a campaign. The counters are part of the campaign's checkpoint.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ast_toolkit.contract import Episode
from ast_toolkit.measures.behaviour import coverage_cell
from ast_toolkit.scenario import CampaignConfig


def failure_key(episode: Episode, desc: np.ndarray) -> str:
    """A failure's kind: the oracles that fired and its coverage cell."""
    return "+".join(episode.failures) + "@" + ",".join(map(str, coverage_cell(desc)))


class TraceChoice:
    """The trace choice of one campaign (``config``: its ``[campaign]`` section)."""

    def __init__(self, config: CampaignConfig):
        self.config = config
        self.failure_traces = 0  # failure traces saved (campaign.max_failure_traces)
        self.traced_kinds: list[str] = []  # failure kinds already traced (failure_traces = "distinct")
        self.record = -math.inf  # the best fitness saved as a record trace
        self.group_records: dict[str, float] = {}  # the same, per candidate group (Candidate.group)
        self.record_traces = 0  # record traces saved (campaign.max_record_traces)

    @property
    def record_or_none(self) -> float | None:
        """The record, None before the first (as the checkpoint holds it)."""
        return self.record if math.isfinite(self.record) else None

    def load(self, ckpt: dict[str, Any]) -> None:
        """The counters of a checkpoint."""
        self.failure_traces = int(ckpt["failure_traces"])
        self.traced_kinds = list(ckpt["traced_kinds"])
        self.record = -math.inf if ckpt["trace_record"] is None else float(ckpt["trace_record"])
        self.group_records = {str(k): float(v) for k, v in ckpt.get("group_records", {}).items()}
        self.record_traces = int(ckpt.get("record_traces", 0))

    def choose(self, outcomes: list[Any], fitness: list[float | None], descs: list[np.ndarray | None],
               groups: list[str | None]) -> dict[int, int]:
        """The episodes of a generation to trace: {position in the generation: episode index}.

        ``fitness`` is None for an invalid episode (never traced).
        """
        c = self.config
        chosen: dict[int, int] = {}
        for j, o in enumerate(outcomes):
            ep = o.episode
            if fitness[j] is None or not ep.failures or self.failure_traces >= c.max_failure_traces:
                continue
            if c.failure_traces == "distinct":
                key = failure_key(ep, descs[j])
                if key in self.traced_kinds:
                    continue
                self.traced_kinds.append(key)
            chosen[j] = o.index
            self.failure_traces += 1
        order = sorted((j for j, f in enumerate(fitness) if f is not None), key=lambda j: (-fitness[j], j))
        for j in order[: c.traces_per_generation]:
            if c.trace_records_only and fitness[j] <= self.record:
                break
            self.record = max(self.record, fitness[j])
            if j not in chosen and self.record_traces < c.max_record_traces:
                chosen[j] = outcomes[j].index
                self.record_traces += 1
        group_best: dict[str, int] = {}
        for j in order if c.traces_per_generation else ():
            if groups[j] is not None:
                group_best.setdefault(groups[j], j)
        for g, j in group_best.items():
            if c.trace_records_only and fitness[j] <= self.group_records.get(g, -math.inf):
                continue
            self.group_records[g] = max(self.group_records.get(g, -math.inf), fitness[j])
            if j not in chosen and self.record_traces < c.max_record_traces:
                chosen[j] = outcomes[j].index
                self.record_traces += 1
        return chosen
