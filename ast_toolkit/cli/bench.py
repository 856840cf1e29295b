"""``ast-toolkit bench``: benchmarks (they print figures; they never fail on a timing)."""

from __future__ import annotations

import statistics
from pathlib import Path
from typing import Annotated

import typer

from ast_toolkit.cli.common import SCENARIO_HELP, UsageError, build_attack, console, fail, load
from ast_toolkit.lanes import lane_laws

bench_app = typer.Typer(help="Benchmarks (they print figures; they never fail on a timing).", no_args_is_help=True)


@bench_app.command("sim")
def bench_sim_cmd(
    scenario: Annotated[Path | None, typer.Argument(help=SCENARIO_HELP)] = None,
    episodes: Annotated[int, typer.Option(min=1, help="episodes per repeat")] = 2,
    repeats: Annotated[int, typer.Option(min=1, help="side-by-side repeats (medians are reported)")] = 3,
) -> None:
    """Environment rollout steps/s against raw JSBSim steps/s, same aircraft and step, one run."""
    sc = load(scenario)
    from ast_toolkit.experiments.throughput import bench_sim
    from ast_toolkit.policies.attacks import Noise

    with console.status("measuring ..."):
        b = bench_sim(sc, Noise(), episodes=episodes, repeats=repeats)
    console.print(f"integration step: {1000.0 / sc.aircraft.integration_hz:g} ms, {sc.substeps} steps per 10 ms frame; policy: uniform noise")
    console.print(f"raw JSBSim:        {b.raw_steps_per_s:12,.0f} steps/s")
    console.print(f"full environment:  {b.env_steps_per_s:12,.0f} steps/s  ({b.env_frames_per_s:,.0f} frames/s)")
    console.print(f"ratio (median of {repeats}): {b.ratio:.3f}   per repeat: {', '.join(f'{r:.3f}' for r in b.ratios)}")
    if b.builtin_ratio is not None:
        laws = "; ".join(law.describe() for law in lane_laws(sc).values())
        console.print(f"lanes: {laws}", highlight=False, soft_wrap=True)
        console.print(f"ratio on the built-in law, same repeats (median): {b.builtin_ratio:.3f}   per repeat: "
                      f"{', '.join(f'{r:.3f}' for r in b.builtin_ratios)}")


@bench_app.command("lanes")
def bench_lanes_cmd(
    scenario: Annotated[Path, typer.Argument(help="a scenario whose COM or MON runs a plug-in or an FMU")],
    seed: Annotated[int, typer.Option(help="the episode seed")] = 0,
) -> None:
    """A scenario's lane laws against the built-in law: the nominal landing and the scripted attacks
    bangbang, integrator and bounce, flown with the scenario's lanes, with no MON delay, and with both
    lanes on the built-in law; d without delay, the largest order difference, bit-for-bit equality."""
    sc = load(scenario)
    if sc.fcc.com.builtin and sc.fcc.mon.builtin:
        fail(f"{scenario}: both lanes run the built-in law: nothing to compare (name a law or an FMU in "
             "[fcc.com] or [fcc.mon])")
    from ast_toolkit.experiments.throughput import bench_lanes
    from ast_toolkit.policies import NOMINAL
    from ast_toolkit.policies.attacks import BangBang, Bounce, Integrator

    for law in lane_laws(sc).values():
        console.print(law.describe(), highlight=False, soft_wrap=True)
    with console.status("flying ..."):
        rows = bench_lanes(sc, {"nominal": NOMINAL, "bangbang": BangBang(frame_s=sc.fcc.frame_s),
                                "integrator": Integrator(frame_s=sc.fcc.frame_s), "bounce": Bounce()}, seed=seed)
    for r in rows:
        console.print(f"{r.attack:10s} frames {r.frames[0]} vs {r.frames[1]} built-in; max d without delay "
                      f"{r.max_d_no_delay_deg:.3g} deg; max |order - built-in| COM {r.max_order_diff_deg['com']:.3g}, "
                      f"MON {r.max_order_diff_deg['mon']:.3g} deg; bit for bit: {'yes' if r.identical else 'no'}",
                      highlight=False, soft_wrap=True)


@bench_app.command("workers")
def bench_workers_cmd(
    scenario: Annotated[Path | None, typer.Argument(help=SCENARIO_HELP)] = None,
    episodes: Annotated[int, typer.Option(min=2, help="rollouts per measurement")] = 8,
    repeats: Annotated[int, typer.Option(min=1, help="alternating repeats (medians are reported)")] = 3,
) -> None:
    """Evaluation throughput with 1 and 2 worker processes, side by side in one run."""
    sc = load(scenario)
    from ast_toolkit.experiments.throughput import bench_workers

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
    from ast_toolkit.experiments.throughput import bench_trace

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


@bench_app.command("stl")
def bench_stl_cmd(
    scenario: Annotated[Path | None, typer.Argument(help=SCENARIO_HELP)] = None,
    repeats: Annotated[int, typer.Option(min=1, help="side-by-side repeats (medians are reported)")] = 5,
) -> None:
    """Robustness of the five built-in oracles as STL requirements on a nominal episode, against flying it."""
    sc = load(scenario)
    from ast_toolkit.experiments.throughput import bench_stl
    from ast_toolkit.policies import NOMINAL

    with console.status("measuring ..."):
        b = bench_stl(sc, NOMINAL, repeats=repeats)
    console.print(f"episode: nominal, {b.frames} frames, flown in {b.rollout_s:.3f} s (median)", highlight=False)
    console.print(f"robustness of the 5 oracles as requirements: {1000 * b.evaluate_s:.1f} ms (median; parse, "
                  "trace and robustness)", highlight=False)
    console.print(f"ratio (median of {repeats}): {b.ratio:.2%} of the rollout   per repeat: "
                  f"{', '.join(f'{r:.2%}' for r in b.ratios)}", highlight=False)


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
    from ast_toolkit.evaluation.base import EvaluatorError
    from ast_toolkit.experiments.throughput import bench_ray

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


@bench_app.command("battery")
def bench_battery_cmd(
    scenario: Annotated[Path | None, typer.Argument(help=SCENARIO_HELP)] = None,
    seed: Annotated[int, typer.Option(help="the episode seed")] = 0,
    all_attacks: Annotated[bool, typer.Option("--all", help="fly every attack, not only up to the first trip")] = False,
) -> None:
    """The battery of scripted attacks an engineer flies first (held set-points, bang-bang, the
    bounce, square waves from heights and events; ast_toolkit.experiments.battery), in order, until
    the first monitor trip: the attack that tripped and when, or the best d held for the monitor's
    confirmation frames."""
    import json

    from rich.progress import Progress

    from ast_toolkit.experiments.battery import battery, fly_battery

    sc = load(scenario)
    total = sum(1 for _ in battery())
    with Progress(console=console, transient=True) as bar:
        task = bar.add_task("flying the battery", total=total)
        res = fly_battery(sc, seed, stop_at_trip=not all_attacks,
                          on_attack=lambda n, _spec: bar.update(task, completed=n))
    if res.tripped is not None:
        console.print(f"tripped: {json.dumps(res.tripped)} at {res.trip_time_s:.2f} s", highlight=False, soft_wrap=True)
    else:
        console.print(f"no trip in {res.flown} attacks", highlight=False)
    console.print(f"attacks flown: {res.flown} of {total} (seed {seed})", highlight=False)
    console.print(f"best d held for {sc.monitor.confirm_frames} frames: {res.best_sustained_d_deg:.3f} deg, by "
                  f"{json.dumps(res.best_attack)}", highlight=False, soft_wrap=True)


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


# -- the mutation benchmark and the mechanisms benchmark (ast_toolkit.experiments.mutants, .mechanisms) ------

_RL_BUDGET = ("RL attackers (sac, ramp_kl, ramp_w, leads) get the same simulated time instead: the budget times "
              "the duration of the nominal episode (seed 0, no attack), as a campaign.sim_seconds budget")


def _agent_names(agents: str) -> list[str]:
    return [a.strip() for a in agents.split(",") if a.strip()]


def _bench_command(name: str, scenario: Path | None, options: dict[str, object]) -> str:
    """The command line that writes these tables (in the Markdown)."""
    import shlex

    parts = ["ast-toolkit", "bench", name] + ([str(scenario)] if scenario is not None else [])
    for key, value in options.items():
        if value is not None:
            parts += [f"--{key}", str(value)]
    return shlex.join(parts)


def _interrupted() -> None:
    from ast_toolkit.cli.common import err_console

    err_console.print("interrupted; run the same command again to continue where it stopped")
    raise typer.Exit(130)


@bench_app.command("mutants")
def bench_mutants_cmd(
    agents: Annotated[str, typer.Option(help="comma-separated attackers, e.g. cmaes,map_elites")] = "cmaes",
    budget: Annotated[int, typer.Option(min=1, help="episodes per campaign; " + _RL_BUDGET)] = 100,
    seeds: Annotated[int, typer.Option(min=1, help="campaign seeds per attacker and mutant (0 .. K-1)")] = 1,
    manifest: Annotated[Path | None, typer.Option(help="benchmark manifest (default: the one installed with the package, a copy of scenarios/benchmarks/mutants.toml)")] = None,
    only: Annotated[str | None, typer.Option(help="comma-separated entry names to fly (default: every trippable mutant and the control)")] = None,
    out: Annotated[Path | None, typer.Option(help="folder for mutants.md, mutants.csv and mutants_score.csv (default: --runs)")] = None,
    runs: Annotated[Path | None, typer.Option(help="folder of the run folders, RUNS/<entry>/<attacker>/seed-<s> (default runs/bench-mutants)")] = None,
    workers: Annotated[int, typer.Option(min=0, help="rollout worker processes; 1 = in this process, 0 = one per core")] = 1,
    params: Annotated[Path | None, typer.Option(help="TOML file of the attackers' hyper-parameters, as a scenario's campaign.params table holds them (e.g. a portfolio's arms list), for every campaign (default: each attacker's defaults)")] = None,
) -> None:
    """Mutation score: per attacker, the planted MON differences it trips (a campaign per mutant and
    seed, stopped at its first trip or the budget), the episodes it took, the cause named against the
    planted one, and whether the false-alarm control tripped. Interrupted, the same command continues."""
    from ast_toolkit.agents import AgentError
    from ast_toolkit.campaign import CampaignError
    from ast_toolkit.cli.common import err_console
    from ast_toolkit.experiments.manifest import MANIFEST_PATH, BenchmarkError, check_manifest, load_manifest
    from ast_toolkit.experiments.mutants import run_mutants, write_mutant_tables
    from ast_toolkit.scenario import ScenarioError, read_params_file

    runs = runs or Path("runs") / "bench-mutants"
    out = out or runs
    names = _agent_names(agents)
    command = _bench_command("mutants", None, {"agents": ",".join(names), "budget": budget, "seeds": seeds,
                                               "manifest": manifest, "only": only, "out": out, "runs": runs,
                                               "workers": workers, "params": params})

    done: list = []

    def on_run(r, i, total) -> None:
        what = f"tripped at episode {r.first_trip_episodes} ({r.mechanism})" if r.tripped else \
            f"no trip in {r.episodes} episodes (best sustained d {r.best_sustained_d_deg:.2f} deg)"
        err_console.print(f"[{i}/{total}] {r.entry} {r.agent} seed {r.seed}: {what}", highlight=False)
        done.append(r)
        write_mutant_tables(out, done, bench, command)  # the tables so far, after every campaign

    try:
        bench = load_manifest(manifest or MANIFEST_PATH)
        check_manifest(bench)
        results = run_mutants(bench, names, budget, seeds, runs, workers,
                              only=_agent_names(only) if only else None, on_run=on_run,
                              params=None if params is None else read_params_file(params))
    except (BenchmarkError, AgentError, CampaignError, ScenarioError) as err:
        fail(str(err))
    except KeyboardInterrupt:
        _interrupted()
    md, *csvs = write_mutant_tables(out, results, bench, command)
    typer.echo(md.read_text())
    console.print(f"written: {md}, {', '.join(str(c) for c in csvs)}", highlight=False)


@bench_app.command("mechanisms")
def bench_mechanisms_cmd(
    scenario: Annotated[Path | None, typer.Argument(help=SCENARIO_HELP)] = None,
    agents: Annotated[str, typer.Option(help="comma-separated attackers, e.g. cmaes,map_elites,curiosity_es")] = "cmaes",
    budget: Annotated[int, typer.Option(min=1, help="episodes per campaign; " + _RL_BUDGET)] = 1000,
    seeds: Annotated[int, typer.Option(min=1, help="campaign seeds per attacker (0 .. K-1)")] = 3,
    out: Annotated[Path | None, typer.Option(help="folder for mechanisms.md and mechanisms.csv (default: --runs)")] = None,
    runs: Annotated[Path | None, typer.Option(help="folder of the run folders, RUNS/<scenario>/<attacker>/seed-<s> (default runs/bench-mechanisms)")] = None,
    workers: Annotated[int, typer.Option(min=0, help="rollout worker processes; 1 = in this process, 0 = one per core")] = 1,
) -> None:
    """Mechanisms found: per attacker and seed, a campaign that stops once the three named mechanisms
    (high-frequency input, integrator drift, landing bounce / mode mismatch) have all tripped, or at
    the budget; the table gives the mechanisms found and the episodes to each one's first trip.
    Interrupted, the same command continues."""
    from ast_toolkit.agents import AgentError
    from ast_toolkit.campaign import CampaignError
    from ast_toolkit.cli.common import err_console
    from ast_toolkit.experiments.manifest import BenchmarkError
    from ast_toolkit.experiments.mechanisms import run_mechanisms, write_mechanism_tables

    sc = load(scenario)
    runs = runs or Path("runs") / "bench-mechanisms"
    out = out or runs
    names = _agent_names(agents)
    command = _bench_command("mechanisms", scenario, {"agents": ",".join(names), "budget": budget, "seeds": seeds,
                                                      "out": out, "runs": runs, "workers": workers})

    done: list = []

    def on_run(r, i, total) -> None:
        err_console.print(f"[{i}/{total}] {r.agent} seed {r.seed}: {r.found} of 3 mechanisms in {r.episodes} episodes",
                          highlight=False)
        done.append(r)
        write_mechanism_tables(out, done, sc.name, command)  # the tables so far, after every campaign

    try:
        results = run_mechanisms(sc, sc.name, names, budget, seeds, runs, workers, on_run=on_run)
    except (BenchmarkError, AgentError, CampaignError) as err:
        fail(str(err))
    except KeyboardInterrupt:
        _interrupted()
    md, csv_path = write_mechanism_tables(out, results, sc.name, command)
    typer.echo(md.read_text())
    console.print(f"written: {md}, {csv_path}", highlight=False)


@bench_app.command("pca")
def bench_pca_cmd(
    runs: Annotated[list[Path], typer.Argument(help="folders of run folders, RUNS/<scenario>/<attacker>/seed-<s> (as bench mechanisms writes them)")],
    out: Annotated[Path | None, typer.Option(help="folder for pca.md and pca.csv (default: the first RUNS)")] = None,
) -> None:
    """The ISSTA 2024 study's PCA views side by side with each attacker's: the explained-variance shares of
    the first three components over the traced trips' action spectra and their 20 most rewarding states,
    and how the three mechanisms separate. One row per attacker and parameterisation; reads the run
    folders only."""
    from ast_toolkit.analysis.rundata import ReportError
    from ast_toolkit.experiments.pca import PcaError, attacker_pca, grouped_campaigns, write_pca_tables

    out = out or runs[0]
    command = _bench_command("pca", None, {"out": out}).replace("bench pca", "bench pca " + " ".join(map(str, runs)))
    try:
        rows = [attacker_pca(label, dirs) for label, dirs in grouped_campaigns(runs).items()]
    except (PcaError, ReportError) as err:
        fail(str(err))
    md, csv_path = write_pca_tables(out, rows, command)
    typer.echo(md.read_text())
    console.print(f"written: {md}, {csv_path}", highlight=False)
