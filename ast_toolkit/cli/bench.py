"""``ast-toolkit bench``: benchmarks (they print figures; they never fail on a timing)."""

from __future__ import annotations

import statistics
from pathlib import Path
from typing import Annotated

import typer

from ast_toolkit.cli.common import SCENARIO_HELP, UsageError, build_attack, console, fail, load

bench_app = typer.Typer(help="Benchmarks (they print figures; they never fail on a timing).", no_args_is_help=True)


@bench_app.command("sim")
def bench_sim_cmd(
    scenario: Annotated[Path | None, typer.Argument(help=SCENARIO_HELP)] = None,
    episodes: Annotated[int, typer.Option(min=1, help="episodes per repeat")] = 2,
    repeats: Annotated[int, typer.Option(min=1, help="side-by-side repeats (medians are reported)")] = 3,
) -> None:
    """Environment rollout steps/s against raw JSBSim steps/s, same aircraft and step, one run."""
    sc = load(scenario)
    from ast_toolkit.bench import bench_sim
    from ast_toolkit.policies.attacks import Noise

    with console.status("measuring ..."):
        b = bench_sim(sc, Noise(), episodes=episodes, repeats=repeats)
    console.print(f"integration step: {1000.0 / sc.aircraft.integration_hz:g} ms, {sc.substeps} steps per 10 ms frame; policy: uniform noise")
    console.print(f"raw JSBSim:        {b.raw_steps_per_s:12,.0f} steps/s")
    console.print(f"full environment:  {b.env_steps_per_s:12,.0f} steps/s  ({b.env_frames_per_s:,.0f} frames/s)")
    console.print(f"ratio (median of {repeats}): {b.ratio:.3f}   per repeat: {', '.join(f'{r:.3f}' for r in b.ratios)}")


@bench_app.command("workers")
def bench_workers_cmd(
    scenario: Annotated[Path | None, typer.Argument(help=SCENARIO_HELP)] = None,
    episodes: Annotated[int, typer.Option(min=2, help="rollouts per measurement")] = 8,
    repeats: Annotated[int, typer.Option(min=1, help="alternating repeats (medians are reported)")] = 3,
) -> None:
    """Evaluation throughput with 1 and 2 worker processes, side by side in one run."""
    sc = load(scenario)
    from ast_toolkit.bench import bench_workers

    with console.status("measuring ..."):
        b = bench_workers(sc, episodes=episodes, repeats=repeats)
    for w, rates in sorted(b.rates.items()):
        console.print(f"{w} worker(s): {sorted(rates)[len(rates) // 2]:.2f} episodes/s (median; per repeat: "
                      f"{', '.join(f'{r:.2f}' for r in rates)})")
    console.print(f"speed-up 2 vs 1 workers (median of {repeats}): {b.speedup:.2f}x   per repeat: "
                  f"{', '.join(f'{r:.2f}' for r in b.speedups)}")


@bench_app.command("trace")
def bench_trace_cmd(
    scenario: Annotated[Path | None, typer.Argument(help=SCENARIO_HELP)] = None,
    attack: Annotated[str, typer.Option(help="scripted attack that flies the episode (bounce: a whole landing with events)")] = "bounce",
    repeats: Annotated[int, typer.Option(min=1, help="repeats (medians are reported)")] = 3,
) -> None:
    """Size, write and read time of one episode's trace, against the time to fly that episode."""
    sc = load(scenario)
    from ast_toolkit.bench import bench_trace

    try:
        policy = build_attack(attack, [], sc.fcc.frame_s)
    except UsageError as err:
        fail(str(err))
    with console.status("measuring ..."):
        b = bench_trace(sc, policy, repeats=repeats)
    console.print(f"episode: {attack}, {b.frames} frames, flown in {b.rollout_s:.3f} s", highlight=False)
    console.print(f"trace:   {b.size_bytes / 1e6:.2f} MB ({b.size_bytes / b.frames:.0f} bytes per frame)", highlight=False)
    console.print(f"write:   {b.write_s:.3f} s = {b.write_per_rollout:.1%} of the rollout", highlight=False)
    console.print(f"read:    {b.read_s:.3f} s (checksums, frames against the data digest)", highlight=False)


@bench_app.command("ray")
def bench_ray_cmd(
    scenario: Annotated[Path | None, typer.Argument(help=SCENARIO_HELP)] = None,
    episodes: Annotated[int, typer.Option(min=1, help="rollouts per measurement")] = 16,
    repeats: Annotated[int, typer.Option(min=1, help="alternating repeats (medians are reported)")] = 3,
    workers: Annotated[int, typer.Option(min=1, help="worker processes, and Ray actors")] = 2,
    address: Annotated[str | None, typer.Option(help="Ray cluster to join, HOST:PORT or auto (default: a local Ray instance)")] = None,
) -> None:
    """Evaluation throughput on Ray actors against worker processes, same workers, one run."""
    sc = load(scenario)
    from ast_toolkit.bench import bench_ray
    from ast_toolkit.tasks import EvaluatorError

    try:
        with console.status("measuring ..."):
            b = bench_ray(sc, episodes=episodes, repeats=repeats, workers=workers, address=address)
    except EvaluatorError as err:
        fail(str(err))
    for name, rates in (("worker processes", b.process_rates), ("Ray actors", b.ray_rates)):
        console.print(f"{b.workers} {name + ':':17} {statistics.median(rates):.2f} episodes/s (median; per repeat: "
                      f"{', '.join(f'{r:.2f}' for r in rates)})")
    console.print(f"Ray / processes (median of {repeats}): {b.ratio:.3f}   per repeat: "
                  f"{', '.join(f'{r:.3f}' for r in b.ratios)}")


@bench_app.command("sac-pendulum")
def bench_sac_pendulum_cmd(
    steps: Annotated[int, typer.Option(min=1, help="environment steps of training")] = 15_000,
    seed: Annotated[int, typer.Option(help="seed of the environment and the learner")] = 0,
    eval_episodes: Annotated[int, typer.Option(min=1, help="evaluation episodes after training")] = 10,
) -> None:
    """SAC (ast_toolkit.agents.sac) on Gymnasium's Pendulum-v1: training, then evaluation returns."""
    import time

    import torch
    from rich.progress import Progress

    from ast_toolkit.agents.sac import train_gym

    torch.set_num_threads(1)
    t0 = time.perf_counter()
    with Progress(console=console, transient=True) as bar:
        task = bar.add_task("training SAC on Pendulum-v1", total=steps)
        res = train_gym("Pendulum-v1", total_steps=steps, seed=seed, eval_episodes=eval_episodes,
                        on_step=lambda n: bar.update(task, completed=n) if n % 100 == 0 else None)
    wall_s = time.perf_counter() - t0
    last = res.episode_returns[-10:]
    console.print(f"trained {res.steps} steps in {wall_s:.0f} s (seed {seed}); last {len(last)} training returns: "
                  f"{', '.join(f'{r:.0f}' for r in last)}")
    console.print(f"evaluation ({eval_episodes} episodes, mean action): mean {statistics.mean(res.eval_returns):.1f}, "
                  f"median {statistics.median(res.eval_returns):.1f}, min {min(res.eval_returns):.1f}  "
                  f"(solved above -300)")
