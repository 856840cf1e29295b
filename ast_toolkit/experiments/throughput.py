"""Throughput and cost (``ast-toolkit bench sim``, ``workers``, ``ray``, ``trace``, ``stl``): figures to
print, never pass/fail tests."""

from __future__ import annotations

import statistics
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from ast_toolkit.policies import Policy
from ast_toolkit.scenario import Scenario, scenario_from_dict
from ast_toolkit.sim.aircraft import Aircraft
from ast_toolkit.sim.core import rollout
from ast_toolkit.traces import read_trace, write_trace

if TYPE_CHECKING:
    from ast_toolkit.evaluation.local import Evaluator, Task


@dataclass(frozen=True)
class SimBench:
    """Throughput of the full environment against raw JSBSim, same aircraft and step.

    Attributes:
        env_steps_per_s: JSBSim integration steps per wall second inside full rollouts (operator,
            lanes, monitor, oracles, recording and the policy included); median over repeats.
        env_frames_per_s: 10 ms frames per wall second in the same rollouts.
        raw_steps_per_s: ``FGFDMExec.run()`` calls per wall second on the trimmed aircraft alone.
        ratio: env_steps_per_s / raw_steps_per_s (1.0 = our code costs nothing).
        ratios: the per-repeat ratios, each measured side by side.
        builtin_ratio: for a scenario whose lanes run other laws (plug-ins, FMUs), the same ratio
            with both lanes on the built-in law, measured in the same repeats; None otherwise.
        builtin_ratios: its per-repeat values.
    """

    env_steps_per_s: float
    env_frames_per_s: float
    raw_steps_per_s: float
    ratio: float
    ratios: tuple[float, ...]
    builtin_ratio: float | None = None
    builtin_ratios: tuple[float, ...] = ()


def builtin_lanes(scenario: Scenario) -> Scenario | None:
    """The scenario with both lanes on the built-in law (its ``[fcc.lane]``), or None when they are."""
    if scenario.fcc.com.builtin and scenario.fcc.mon.builtin:
        return None
    data = scenario.to_dict()
    for lane in ("com", "mon"):
        table = getattr(scenario.fcc, lane)
        data["fcc"][lane] = {} if not table.builtin else data["fcc"].get(lane, {})
    return scenario_from_dict(data, "<the scenario on the built-in law>")


def _raw_steps_per_s(scenario: Scenario, steps: int) -> float:
    ac = Aircraft(scenario.aircraft)
    trim = ac.trim(scenario.aircraft.h_agl_ft, scenario.aircraft.vc_kts, -scenario.aircraft.glide_path_deg)
    ac.reset(trim)
    run = ac.fdm.run
    t0 = time.perf_counter()
    for _ in range(steps):
        run()
    return steps / (time.perf_counter() - t0)


def bench_sim(scenario: Scenario, policy: Policy, episodes: int = 2, repeats: int = 3) -> SimBench:
    """Measure, alternating in one process, full rollouts and raw JSBSim stepping ``repeats`` times
    (and, for lanes on other laws than the built-in one, the same rollouts on the built-in law)."""
    rollout(policy, scenario, 0)  # warm: trim and executive creation outside the timing
    baseline = builtin_lanes(scenario)
    builtin_ratios = []
    if baseline is not None:
        rollout(policy, baseline, 0)
    env_rates, frame_rates, raw_rates, ratios = [], [], [], []
    for r in range(repeats):
        if baseline is not None:
            t0 = time.perf_counter()
            frames = sum(rollout(policy, baseline, r * episodes + i).frames for i in range(episodes))
            wall = time.perf_counter() - t0
            builtin_steps = frames * baseline.substeps / wall
        t0 = time.perf_counter()
        frames = sum(rollout(policy, scenario, r * episodes + i).frames for i in range(episodes))
        wall = time.perf_counter() - t0
        env_steps = frames * scenario.substeps / wall
        raw = _raw_steps_per_s(scenario, frames * scenario.substeps // episodes)
        env_rates.append(env_steps)
        frame_rates.append(frames / wall)
        raw_rates.append(raw)
        ratios.append(env_steps / raw)
        if baseline is not None:
            builtin_ratios.append(builtin_steps / raw)
    return SimBench(
        env_steps_per_s=statistics.median(env_rates),
        env_frames_per_s=statistics.median(frame_rates),
        raw_steps_per_s=statistics.median(raw_rates),
        ratio=statistics.median(ratios),
        ratios=tuple(ratios),
        builtin_ratio=statistics.median(builtin_ratios) if builtin_ratios else None,
        builtin_ratios=tuple(builtin_ratios),
    )


@dataclass(frozen=True)
class LaneEquivalence:
    """One episode of a scenario whose lanes run other laws, against the same episode on the built-in law.

    Attributes:
        attack: the policy flown (``nominal`` or a scripted attack's kind).
        frames: the frames flown with the scenario's lanes, and with the built-in law.
        max_d_no_delay_deg: the largest d with the scenario's lanes and no MON delay (0 for two
            implementations of one law).
        max_order_diff_deg: for each lane, the largest |order - built-in order| over the common frames.
        identical: every column of every frame, and every event, equal bit for bit.
    """

    attack: str
    frames: tuple[int, int]
    max_d_no_delay_deg: float
    max_order_diff_deg: dict[str, float]
    identical: bool


def bench_lanes(scenario: Scenario, attacks: dict[str, Policy], seed: int = 0) -> list[LaneEquivalence]:
    """Fly each of ``attacks`` with the scenario's lanes, with no MON delay, and on the built-in law
    (:func:`builtin_lanes`), and compare.

    Raises:
        ValueError: both lanes already run the built-in law.
    """
    import numpy as np

    baseline = builtin_lanes(scenario)
    if baseline is None:
        raise ValueError("both lanes run the built-in law: nothing to compare")
    nodelay = scenario.with_updates({"fcc.max_delay_s": 0.0})
    out = []
    for name, policy in attacks.items():
        flown, ref, still = rollout(policy, scenario, seed), rollout(policy, baseline, seed), rollout(policy, nodelay, seed)
        n = min(flown.frames, ref.frames)
        diffs = {lane: float(np.max(np.abs(flown[f"{lane}_order_deg"][:n] - ref[f"{lane}_order_deg"][:n]), initial=0.0))
                 for lane in ("com", "mon")}
        same = (flown.frames == ref.frames and bool(np.array_equal(flown.data.view(np.uint64), ref.data.view(np.uint64)))
                and [(e.time_s, e.kind, e.evidence) for e in flown.events] == [(e.time_s, e.kind, e.evidence)
                                                                               for e in ref.events])
        out.append(LaneEquivalence(name, (flown.frames, ref.frames), float(np.max(still["d_deg"], initial=0.0)),
                                   diffs, same))
    return out


@dataclass(frozen=True)
class WorkersBench:
    """Evaluation throughput against the number of worker processes.

    Attributes:
        rates: episodes per wall second, per worker count, one per repeat.
        speedups: rate(2 workers) / rate(1 worker), per repeat (measured back to back).
        speedup: their median.
    """

    rates: dict[int, list[float]]
    speedups: tuple[float, ...]
    speedup: float


def bench_workers(scenario: Scenario, episodes: int = 8, repeats: int = 3) -> WorkersBench:
    """Time the same ``episodes`` rollouts (uniform-noise policies, distinct seeds) on 1 and 2 workers.

    Each pool is started and warmed (its simulators created) before it is timed; the two are
    measured alternately ``repeats`` times.
    """
    from ast_toolkit.evaluation.local import ProcessEvaluator, Task
    from ast_toolkit.policies.attacks import Noise

    tasks = [Task(i, 1000 + i, Noise().spec()) for i in range(episodes)]
    pools = {w: ProcessEvaluator(scenario, workers=w) for w in (1, 2)}
    rates: dict[int, list[float]] = {1: [], 2: []}
    try:
        for w, ev in pools.items():
            ev.map(tasks[:w])  # start and warm the workers
        for _ in range(repeats):
            for w, ev in pools.items():
                t0 = time.perf_counter()
                out = ev.map(tasks)
                wall = time.perf_counter() - t0
                if any(o.episode is None for o in out):
                    raise RuntimeError("a benchmark rollout failed: " + "; ".join(o.error or "" for o in out))
                rates[w].append(episodes / wall)
    finally:
        for ev in pools.values():
            ev.close()
    speedups = tuple(b / a for a, b in zip(rates[1], rates[2], strict=True))
    return WorkersBench(rates, speedups, statistics.median(speedups))


@dataclass(frozen=True)
class RayBench:
    """Evaluation throughput of the Ray backend against worker processes, same number of workers.

    Attributes:
        workers: worker processes, and Ray actors.
        process_rates: episodes per wall second on worker processes, one per repeat.
        ray_rates: episodes per wall second on Ray actors, one per repeat.
        ratios: ray rate / process rate, per repeat (measured back to back).
        ratio: their median (1.0 = Ray costs nothing).
    """

    workers: int
    process_rates: tuple[float, ...]
    ray_rates: tuple[float, ...]
    ratios: tuple[float, ...]
    ratio: float


def _timed_rate(evaluator: Evaluator, tasks: list[Task]) -> float:
    """Episodes per wall second for ``tasks`` on ``evaluator``; a failed rollout is an error."""
    t0 = time.perf_counter()
    out = evaluator.map(tasks)
    wall = time.perf_counter() - t0
    if any(o.episode is None for o in out):
        raise RuntimeError("a benchmark rollout failed: " + "; ".join(o.error or "" for o in out))
    return len(tasks) / wall


def bench_ray(scenario: Scenario, episodes: int = 16, repeats: int = 3, workers: int = 2,
              address: str | None = None) -> RayBench:
    """Time the same ``episodes`` rollouts on ``workers`` processes and on ``workers`` Ray actors.

    Uniform-noise policies with distinct seeds. Both backends are started and warmed (every
    simulator created) before anything is timed, then measured alternately ``repeats`` times.
    ``address`` joins a Ray cluster; None starts a local Ray instance.

    Raises:
        EvaluatorError: Ray not installed, or the cluster cannot be joined.
    """
    from ast_toolkit.evaluation.local import ProcessEvaluator, Task
    from ast_toolkit.evaluation.ray import RayEvaluator
    from ast_toolkit.policies.attacks import Noise

    tasks = [Task(i, 1000 + i, Noise().spec()) for i in range(episodes)]
    ray_ev = RayEvaluator(scenario, workers=workers, address=address)
    proc_ev = ProcessEvaluator(scenario, workers=workers)
    process_rates, ray_rates = [], []
    try:
        for ev in (proc_ev, ray_ev):
            ev.map(tasks[:workers])  # start and warm every worker
        for _ in range(repeats):
            process_rates.append(_timed_rate(proc_ev, tasks))
            ray_rates.append(_timed_rate(ray_ev, tasks))
    finally:
        proc_ev.close()
        ray_ev.close()
    ratios = tuple(r / p for p, r in zip(process_rates, ray_rates, strict=True))
    return RayBench(workers, tuple(process_rates), tuple(ray_rates), ratios, statistics.median(ratios))


# -- bench trace: writing and reading a trace against flying its episode ------------------------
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


@dataclass(frozen=True)
class StlBench:
    """Robustness of the built-in oracles written as requirements against flying the episode.

    Attributes:
        frames: frames of the episode (the trace has one sample more: the terminal state).
        rollout_s: wall seconds to fly it, median of the repeats.
        evaluate_s: wall seconds to evaluate the five requirements on it (parse, trace build and
            robustness signals; the deciding sub-formula when falsified), median of the repeats.
        ratio: median over the repeats of evaluate / rollout, each pair measured side by side.
        ratios: the per-repeat ratios.
    """

    frames: int
    rollout_s: float
    evaluate_s: float
    ratio: float
    ratios: tuple[float, ...]


def bench_stl(scenario: Scenario, policy: Policy, seed: int = 0, repeats: int = 5) -> StlBench:
    """Fly one episode and evaluate the oracles as requirements on it, ``repeats`` times side by side."""
    from ast_toolkit.requirements import Requirements
    from ast_toolkit.scenario import oracle_requirements

    specs = [(r["name"], r["formula"], r["description"]) for r in oracle_requirements(scenario)]
    episode = rollout(policy, scenario, seed)  # warm: trim and executive creation outside the timing
    Requirements(specs).evaluate_episode(episode)
    rollouts, evals, ratios = [], [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        episode = rollout(policy, scenario, seed)
        t1 = time.perf_counter()
        Requirements(specs).evaluate_episode(episode)
        t2 = time.perf_counter()
        rollouts.append(t1 - t0)
        evals.append(t2 - t1)
        ratios.append((t2 - t1) / (t1 - t0))
    return StlBench(episode.frames, statistics.median(rollouts), statistics.median(evals),
                    statistics.median(ratios), tuple(ratios))
