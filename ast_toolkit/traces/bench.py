"""Benchmark of trace writing and reading against the episode they record: figures, never a test."""

from __future__ import annotations

import statistics
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from ast_toolkit.policies import Policy
from ast_toolkit.scenario import Scenario
from ast_toolkit.sim.core import rollout
from ast_toolkit.traces.mcap_io import read_trace, write_trace


@dataclass(frozen=True)
class TraceBench:
    """Cost of one trace, medians over repeats.

    Attributes:
        frames: frames of the episode.
        rollout_s: wall seconds to fly the episode (the process's simulator already warm).
        write_s: wall seconds of :func:`write_trace` (encoding, compression, fsync, rename).
        read_s: wall seconds of :func:`read_trace` (every checksum, the data against its digest).
        size_bytes: the trace file's size.
    """

    frames: int
    rollout_s: float
    write_s: float
    read_s: float
    size_bytes: int

    @property
    def write_per_rollout(self) -> float:
        """write_s / rollout_s: what saving this episode adds to having flown it."""
        return self.write_s / self.rollout_s


def bench_trace(scenario: Scenario, policy: Policy, seed: int = 0, repeats: int = 3) -> TraceBench:
    """Fly one episode ``repeats`` times, and write and read its trace ``repeats`` times, in a temp folder."""
    rollout(policy, scenario, seed)  # warm: trim and executive creation outside the timing
    rollouts, writes, reads = [], [], []
    with tempfile.TemporaryDirectory(prefix="ast_toolkit_bench_") as folder:
        path = Path(folder) / "trace.mcap"
        for _ in range(repeats):
            t0 = time.perf_counter()
            episode = rollout(policy, scenario, seed)
            rollouts.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            write_trace(path, episode, scenario, policy, seed=seed)
            writes.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            read_trace(path)
            reads.append(time.perf_counter() - t0)
        size = path.stat().st_size
    return TraceBench(episode.frames, statistics.median(rollouts), statistics.median(writes),
                      statistics.median(reads), size)
