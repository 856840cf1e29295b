"""The ``ast-toolkit`` command. It owns the console: library code never prints."""

from __future__ import annotations

import inspect
import math
import statistics
import sys
from pathlib import Path
from typing import Annotated, Any

import typer
import typer.core
from rich.console import Console
from rich.table import Table
from rich.text import Text

from ast_toolkit import __version__
from ast_toolkit.scenario import DEFAULT_SCENARIO_PATH, Scenario, ScenarioError, load_scenario

#: The command-line parser's exceptions (click's, or the copy of click that newer typer vendors).
_click_errors = sys.modules[typer.BadParameter.__module__]
_NoArgsIsHelp = getattr(_click_errors, "NoArgsIsHelpError", ())


class _Cli(typer.core.TyperGroup):
    """The root command: a mistake on the command line (bad option, value out of range, missing
    argument) is one line on stderr, ``error: ...``, and exit code 2, as every other user error."""

    def main(self, args: Any = None, prog_name: str | None = None, complete_var: str | None = None,
             standalone_mode: bool = True, **extra: Any) -> Any:
        try:
            rv = super().main(args=args, prog_name=prog_name, complete_var=complete_var,
                              standalone_mode=False, **extra)
        except _NoArgsIsHelp as err:
            typer.echo(err.ctx.get_help() if err.ctx else str(err))
            code = err.exit_code
        except _click_errors.UsageError as err:
            where = err.ctx.command_path if err.ctx else "ast-toolkit"
            err_console.print(Text.assemble(("error: ", "bold red"), f"{err.format_message()} (see `{where} --help`)"),
                              highlight=False)
            code = 2
        except _click_errors.Abort:
            err_console.print("aborted")
            code = 1
        else:
            code = rv if isinstance(rv, int) else 0
        if standalone_mode:
            sys.exit(code)
        return code


app = typer.Typer(
    cls=_Cli,
    help="Adaptive stress testing of a COM/MON fly-by-wire pitch law on a JSBSim A320 landing.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
bench_app = typer.Typer(help="Benchmarks (they print figures; they never fail on a timing).", no_args_is_help=True)
app.add_typer(bench_app, name="bench")
scenario_app = typer.Typer(help="Scenario files: write the documented default, check one without flying it.",
                           no_args_is_help=True)
app.add_typer(scenario_app, name="scenario")

#: SCENARIO when none is given: the documented default, shipped inside the package.
_SCENARIO_HELP = f"scenario TOML file (default: the packaged {DEFAULT_SCENARIO_PATH.name})"

console = Console()
err_console = Console(stderr=True, soft_wrap=True)


class UsageError(Exception):
    """A mistake the user can fix: reported as one message, exit code 2."""


def _fail(message: str) -> None:
    err_console.print(Text.assemble(("error: ", "bold red"), message), highlight=False)
    raise typer.Exit(2)


def _load(path: Path | None) -> Scenario:
    try:
        return load_scenario(DEFAULT_SCENARIO_PATH if path is None else path)
    except ScenarioError as err:
        _fail(str(err))
        raise  # unreachable


def _version(value: bool) -> None:
    if value:
        console.print(f"ast-toolkit {__version__}", highlight=False)
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[bool, typer.Option("--version", callback=_version, is_eager=True,
                                          help="print the version and exit")] = False,
) -> None:
    """Adaptive stress testing of a COM/MON fly-by-wire pitch law on a JSBSim A320 landing."""


def _parse_param(item: str, what: str) -> tuple[str, bool | int | float | str | None]:
    """One ``--param KEY=VALUE``: true/false/none, an integer, a finite number, else a string.

    Raises:
        UsageError: no ``=``, no key, or a number that is not finite (``inf``, ``nan``).
    """
    key, sep, value = item.partition("=")
    if not sep or not key:
        raise UsageError(f"--param {item!r}: expected KEY=VALUE ({what})")
    low = value.strip().lower()
    if low in ("true", "false"):
        return key, low == "true"
    if low == "none":
        return key, None
    try:
        return key, int(value)
    except ValueError:
        pass
    try:
        number = float(value)
    except ValueError:
        return key, value
    if not math.isfinite(number):
        raise UsageError(f"--param {key}={value}: must be a finite number")
    return key, number


def _preflight(sc: Scenario, where: Path) -> None:
    """Before anything flies: the nominal start must trim (else UsageError naming the keys), and a
    warning on stderr when the nominal approach cannot land within ``episode.max_time_s``."""
    from ast_toolkit.sim.aircraft import TrimError
    from ast_toolkit.sim.core import approach_time_warning, check_nominal_trim

    try:
        check_nominal_trim(sc)
    except TrimError as err:
        raise UsageError(f"{where}: {err}") from None
    warning = approach_time_warning(sc)
    if warning is not None:
        err_console.print(Text.assemble(("warning: ", "bold yellow"), f"{where}: {warning}"), highlight=False)


def _build_attack(kind: str, params: list[str], frame_s: float):
    from ast_toolkit.policies.attacks import ATTACKS

    if kind not in ATTACKS:
        raise UsageError(f"--attack {kind!r}: unknown attack; allowed: {', '.join(ATTACKS)}")
    factory = ATTACKS[kind]
    accepted = [
        name for name, p in inspect.signature(factory.__init__).parameters.items()
        if name not in ("self", "kw", "frame_s") and p.kind is not inspect.Parameter.VAR_KEYWORD
    ]
    if kind != "bounce":
        accepted.append("start_s")
    kwargs: dict[str, Any] = {}
    for item in params:
        key, parsed = _parse_param(item, "an attack parameter")
        if key not in accepted:
            raise UsageError(f"--param {key!r}: not a parameter of attack {kind!r}; allowed: {', '.join(accepted)}")
        if isinstance(parsed, str | bool):
            raise UsageError(f"--param {item}: expected a number")
        kwargs[key] = parsed
    try:
        return factory(frame_s=frame_s, **kwargs)
    except ValueError as err:  # the attack's own checks: finite numbers, counts >= 1, durations > 0
        raise UsageError(f"--attack {kind} --param {err}") from None


@app.command()
def simulate(
    scenario: Annotated[Path | None, typer.Argument(help=_SCENARIO_HELP)] = None,
    seed: Annotated[int, typer.Option(min=0, help="episode seed (an integer >= 0)")] = 0,
    attack: Annotated[str | None, typer.Option(help="scripted attack: constant, sine, chirp, bangbang, noise, integrator, bounce (default: nominal)")] = None,
    param: Annotated[list[str] | None, typer.Option(help="attack parameter KEY=VALUE, repeatable (e.g. delay=1 amplitude=0.5)")] = None,
) -> None:
    """Fly one episode, nominal or under a scripted attack, and print what happened."""
    sc = _load(scenario)
    from ast_toolkit.policies import NOMINAL
    from ast_toolkit.sim.core import rollout

    if attack is None and param:
        _fail("--param needs --attack")
    try:
        _preflight(sc, scenario)
        policy = NOMINAL if attack is None else _build_attack(attack, param or [], sc.fcc.frame_s)
    except UsageError as err:
        _fail(str(err))
    ep = rollout(policy, sc, seed)

    table = Table(title=f"{sc.name}: {'nominal' if attack is None else attack} (seed {seed})", show_header=False)
    table.add_column("what")
    table.add_column("value")
    table.add_row("episode end", f"{ep.end_reason} after {ep.duration_s:.2f} s simulated")
    if ep.touchdown:
        td = ep.touchdown
        table.add_row("touchdown", f"t = {td['time_s']:.2f} s, sink rate {td['sink_fps']:.2f} ft/s, pitch {td['theta_deg']:.2f} deg")
    else:
        table.add_row("touchdown", "none")
    table.add_row("bounces", str(ep.bounces))
    table.add_row("max d", f"{ep.max_d_deg:.3f} deg at t = {ep.max_d_time_s:.2f} s (threshold {sc.monitor.threshold_deg:g} deg)")
    fired = [f"{name} at {ep.oracles[name].time_s:.2f} s" for name in ep.failures]
    table.add_row("oracles fired", ", ".join(fired) if fired else "none")
    if not ep.valid:
        table.add_row("INVALID", f"simulation fault at {ep.oracles['sim_fault'].time_s:.2f} s: not a finding")
    console.print(table)
    trip = ep.oracles["monitor_trip"]
    if trip is not None:
        ev = trip.evidence
        console.print(
            f"monitor trip: d = {ev['d_deg']:.3f} deg > {ev['threshold_deg']:g} deg for {ev['confirm_frames']} frames; "
            f"modes COM {ev['com_mode']} / MON {ev['mon_mode']}; integrator gap {ev['integrator_gap_deg']:.3f} deg"
        )


@bench_app.command("sim")
def bench_sim_cmd(
    scenario: Annotated[Path | None, typer.Argument(help=_SCENARIO_HELP)] = None,
    episodes: Annotated[int, typer.Option(min=1, help="episodes per repeat")] = 2,
    repeats: Annotated[int, typer.Option(min=1, help="side-by-side repeats (medians are reported)")] = 3,
) -> None:
    """Environment rollout steps/s against raw JSBSim steps/s, same aircraft and step, one run."""
    sc = _load(scenario)
    from ast_toolkit.bench import bench_sim
    from ast_toolkit.policies.attacks import Noise

    with console.status("measuring ..."):
        b = bench_sim(sc, Noise(), episodes=episodes, repeats=repeats)
    console.print(f"integration step: {1000.0 / sc.aircraft.integration_hz:g} ms, {sc.substeps} steps per 10 ms frame; policy: uniform noise")
    console.print(f"raw JSBSim:        {b.raw_steps_per_s:12,.0f} steps/s")
    console.print(f"full environment:  {b.env_steps_per_s:12,.0f} steps/s  ({b.env_frames_per_s:,.0f} frames/s)")
    console.print(f"ratio (median of {repeats}): {b.ratio:.3f}   per repeat: {', '.join(f'{r:.3f}' for r in b.ratios)}")

def _campaign_params(items: list[str]) -> dict[str, object]:
    return dict(_parse_param(item, "an attacker hyper-parameter") for item in items)


#: The command-line flag that sets a scenario key (for error messages in the flag's terms).
_FLAG_OF = {"campaign.agent": "--agent", "campaign.episodes": "--budget", "campaign.seed": "--seed",
            "campaign.policy": "--policy", "campaign.workers": "--workers", "campaign.backend": "--backend",
            "campaign.address": "--address"}


def _flag_errors(err: ScenarioError, source: str) -> str:
    """A refused update, one problem a line, each named by the flag that set it."""
    lines = []
    for p in err.problems:
        flag = _FLAG_OF.get(p.key) or ("--param" if p.key.startswith("campaign.params.") else None)
        if flag is None:
            lines.append(f"{source}: {p.text()}")
        elif flag == "--param":
            lines.append(f"--param {p.key.removeprefix('campaign.params.')}={p.shown}: {p.what}")
        else:
            lines.append(f"{flag} {p.shown}: {p.what} ({p.key})")
    return "\n".join(lines) or str(err)


def _check_out(out: Path) -> None:
    """A run folder that can be written: a folder or a path that can be created as one."""
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: exists and is not a folder; name a folder for the run")
    parent = out
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise UsageError(f"--out {out}: cannot be created ({parent} is a file, not a folder)")


class _Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the campaign is, so that it unwinds as from Ctrl-C (workers killed)."""


def _eta(elapsed_s: float, fraction: float) -> str:
    if fraction <= 0.0 or fraction >= 1.0:
        return "-"
    left = elapsed_s * (1.0 - fraction) / fraction
    return f"{int(left // 3600)}:{int(left % 3600 // 60):02d}:{int(left % 60):02d}"


def _run_campaign(camp, label: str) -> dict:
    """Run ``camp`` with a progress bar that advances per episode (one plain line per generation when
    stderr is not a terminal).

    The first Ctrl-C stops at once, dropping the episodes in flight (exit code 130); a second one
    during the clean-up kills the workers and exits; SIGTERM does what the first Ctrl-C does, says
    so, and exits with 143. The run folder stays resumable in every case (the generation cut short
    is flown again on --resume). A campaign stopped on invalid episodes exits with 3.
    """
    import multiprocessing
    import os
    import signal
    import time

    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    from ast_toolkit.campaign import CampaignStopped
    from ast_toolkit.tasks import EvaluatorError

    c = camp.scenario.campaign
    # The bar counts the budget that applies: episodes, or simulated seconds (an environment-step
    # budget is one in simulated seconds).
    by_episodes = bool(c.episodes) or not c.sim_seconds
    total = float(c.episodes) if by_episodes else c.sim_seconds
    unit = "episodes" if by_episodes else "simulated s"
    done = {"episodes": camp.episodes_used, "sim_s": camp.sim_seconds_used}
    base = done["episodes"] if by_episodes else done["sim_s"]
    t0 = time.monotonic()
    terminal = err_console.is_terminal

    def used() -> float:
        return float(done["episodes"] if by_episodes else done["sim_s"])

    def status_of(p) -> str:
        return (f"gen {p.generation}  best fitness {p.best_fitness:.3f}  best d {p.best_max_d_deg:.2f} deg  "
                f"trips {p.trips}  failures {p.failures}  sim {p.sim_seconds:,.0f} s")

    columns = [TextColumn("[bold]{task.description}"), BarColumn(),
               TextColumn("{task.completed:,.0f}/{task.total:,.0f} " + unit), TimeElapsedColumn(),
               TextColumn("eta"), TimeRemainingColumn(), TextColumn("{task.fields[status]}")]
    bar = Progress(*columns, console=err_console, transient=False, disable=not terminal)
    task = bar.add_task(label, total=total, completed=used(), status="")

    def on_episode(outcome) -> None:
        done["episodes"] += 1
        if outcome.episode is not None:
            done["sim_s"] += outcome.episode.duration_s
        bar.update(task, completed=min(used(), total))

    def on_generation(p) -> None:
        done["episodes"], done["sim_s"] = p.episodes, p.sim_seconds
        bar.update(task, completed=min(used(), total), status=status_of(p))
        if not terminal:
            frac = (used() - base) / max(total - base, 1e-12)
            err_console.print(f"{label}: {used():,.0f}/{total:,.0f} {unit}, eta {_eta(time.monotonic() - t0, frac)}, "
                              f"{status_of(p)}", highlight=False)

    def on_warning(message: str) -> None:
        err_console.print(Text.assemble(("warning: ", "bold yellow"), message), highlight=False)

    def kill_now(signum, frame) -> None:  # a second Ctrl-C (or SIGTERM) during the clean-up
        for child in multiprocessing.active_children():
            child.kill()
        os._exit(143 if signum == signal.SIGTERM else 130)

    def first_signal(signum, frame) -> None:
        signal.signal(signal.SIGINT, kill_now)
        signal.signal(signal.SIGTERM, kill_now)
        raise _Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()

    previous = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    for sig in previous:
        signal.signal(sig, first_signal)
    try:
        with bar:
            try:
                return camp.run(on_generation, on_episode=on_episode, on_warning=on_warning)
            except EvaluatorError as err:  # a backend that could not start, or lost its cluster
                bar.stop()
                _fail(str(err))
                raise  # unreachable
            except CampaignStopped as err:
                bar.stop()
                err_console.print(Text.assemble(("error: ", "bold red"), str(err)), highlight=False)
                raise typer.Exit(3) from None
            except KeyboardInterrupt as err:
                bar.stop()
                what = "terminated (SIGTERM)" if isinstance(err, _Terminated) else "interrupted"
                err_console.print(
                    f"{what} during generation {camp.agent.generation}: its episodes in flight were dropped and the "
                    f"workers stopped; the run folder holds {camp.agent.generation} completed generations and is "
                    f"consistent. Continue with: ast-toolkit run --resume {camp.run_dir}", highlight=False)
                raise typer.Exit(143 if isinstance(err, _Terminated) else 130) from None
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, signal.SIG_DFL if handler is None else handler)


def _print_run(info: dict, run_dir: Path) -> None:
    table = Table(title=f"{info['scenario']}: {info['agent']} on {info['policy']} (seed {info['seed']})",
                  show_header=False)
    table.add_column("what")
    table.add_column("value")
    table.add_row("run folder", str(run_dir))
    table.add_row("generations / episodes", f"{info['generations']} / {info['episodes']}")
    table.add_row("simulated time", f"{info['sim_seconds']:,.0f} s")
    table.add_row("best fitness", "none" if info["best_fitness"] is None else f"{info['best_fitness']:.3f}")
    table.add_row("best max d", f"{info['best_max_d_deg']:.3f} deg")
    table.add_row("monitor trips", str(info["trips"]))
    table.add_row("episodes with a failure", str(info["failures"]))
    ft = info["first_trip"]
    table.add_row("first trip", "none" if ft is None else
                  f"episode {ft['episode']} ({ft['episodes']} episodes, {ft['sim_seconds']:,.0f} s simulated)")
    console.print(table)


@app.command()
def run(
    scenario: Annotated[Path | None, typer.Argument(help=_SCENARIO_HELP + "; not with --resume")] = None,
    agent: Annotated[str | None, typer.Option(help="attacker (overrides campaign.agent); see `ast-toolkit agents`")] = None,
    budget: Annotated[int | None, typer.Option(min=0, help="budget in episodes (overrides campaign.episodes)")] = None,
    seed: Annotated[int | None, typer.Option(min=0, help="campaign seed (overrides campaign.seed)")] = None,
    workers: Annotated[int | None, typer.Option(min=0, help="worker processes (Ray actors), 0 = one per core")] = None,
    policy: Annotated[str | None, typer.Option(help="candidate parameterisation: mlp, linear, fourier, tone")] = None,
    out: Annotated[Path | None, typer.Option(help="run folder (default runs/<scenario>-<agent>-seed<N>)")] = None,
    param: Annotated[list[str] | None, typer.Option(help="attacker hyper-parameter KEY=VALUE, repeatable")] = None,
    resume: Annotated[Path | None, typer.Option(help="continue the interrupted run in this folder")] = None,
    backend: Annotated[str | None, typer.Option(help="where rollouts fly: process, serial or ray (overrides campaign.backend)")] = None,
    address: Annotated[str | None, typer.Option(help="Ray cluster to join, HOST:PORT or auto (with --backend ray; default: a local Ray instance)")] = None,
) -> None:
    """Run a search campaign from the campaign section of a scenario file (flags override it)."""
    from ast_toolkit.agents.base import AgentError
    from ast_toolkit.campaign import Campaign, CampaignError
    from ast_toolkit.evaluate import make_evaluator
    from ast_toolkit.tasks import EvaluatorError

    evaluator = None
    try:
        where = {key: value for key, value in (("campaign.workers", workers), ("campaign.backend", backend),
                                                ("campaign.address", address)) if value is not None}
        if resume is not None:
            if scenario is not None or agent is not None or seed is not None or param or policy:
                raise UsageError("--resume takes the run's own scenario: give only --budget, --workers, --backend "
                                 "and --address with it")
            updates = dict(where)
            if budget is not None:
                updates["campaign.episodes"] = budget
            try:
                camp = Campaign.resume(resume, updates)
            except CampaignError:
                raise
            except ScenarioError as err:  # a flag's value the scenario rules refuse
                raise UsageError(_flag_errors(err, f"--resume {resume}")) from None
            except ValueError as err:
                raise UsageError(f"--resume {resume}: {err}") from None
            _check_address(camp.scenario, address)
            _preflight(camp.scenario, resume / "scenario.toml")
        else:
            sc = _load(scenario)
            updates = dict(where)
            for key, value in (("agent", agent), ("episodes", budget), ("seed", seed), ("policy", policy)):
                if value is not None:
                    updates[f"campaign.{key}"] = value
            if param:
                updates["campaign.params"] = {**sc.campaign.params, **_campaign_params(param)}
            try:
                sc = sc.with_updates(updates, str(scenario or DEFAULT_SCENARIO_PATH)) if updates else sc
            except ScenarioError as err:  # a flag's value the scenario rules refuse
                raise UsageError(_flag_errors(err, str(scenario or DEFAULT_SCENARIO_PATH))) from None
            _check_address(sc, address)
            _preflight(sc, scenario or DEFAULT_SCENARIO_PATH)
            c = sc.campaign
            run_dir = out or Path("runs") / f"{sc.name}-{c.agent}-seed{c.seed}"
            _check_out(run_dir)
            # The backend starts before the run folder is written: a cluster out of reach leaves nothing behind.
            evaluator = make_evaluator(sc, c.workers, c.backend, c.address)
            try:
                camp = Campaign.start(sc, run_dir, evaluator)
            except OSError as err:
                raise UsageError(f"--out {run_dir}: cannot write the run folder ({err.strerror or err})") from None
    except (UsageError, CampaignError, AgentError, EvaluatorError) as err:
        if evaluator is not None:
            evaluator.close()
        _fail(str(err))
    try:
        info = _run_campaign(camp, f"{camp.scenario.campaign.agent}")
    finally:
        if evaluator is not None:
            evaluator.close()
    _print_run(info, camp.run_dir)


def _check_address(sc: Scenario, address: str | None) -> None:
    if address is not None and sc.campaign.backend != "ray":
        raise UsageError(f"--address {address}: a Ray cluster's address, used with --backend ray only "
                         f"(the campaign's backend is {sc.campaign.backend!r})")


@app.command()
def agents() -> None:
    """List the attackers, their default parameterisation and hyper-parameters."""
    from ast_toolkit.agents import AGENTS

    table = Table(title="attackers")
    for col in ("name", "default policy", "hyper-parameters (defaults)", "source"):
        table.add_column(col)
    for name in sorted(AGENTS):
        cls = AGENTS[name]
        params = ", ".join(f"{k}={v.default!r}" for k, v in cls.Config.model_fields.items())
        doc = (inspect.getmodule(cls).__doc__ or "").strip().splitlines()[0]
        table.add_row(name, cls.default_policy, params, doc)
    console.print(table)

@app.command()
def compare(
    scenario: Annotated[Path | None, typer.Argument(help=_SCENARIO_HELP)] = None,
    agents: Annotated[str, typer.Option(help="comma-separated attackers, e.g. random,cem,cmaes,fd,ars")] = "random,cem,cmaes,fd,ars",
    seeds: Annotated[int, typer.Option(min=1, help="campaign seeds per attacker (0 .. N-1)")] = 5,
    budget: Annotated[int, typer.Option(min=1, help="episodes per campaign")] = 200,
    steps: Annotated[int | None, typer.Option(min=1, help="budget in environment steps (frames) per campaign instead of episodes")] = None,
    policy: Annotated[str | None, typer.Option(help="one parameterisation for every attacker (mlp, linear, fourier, tone); default: each attacker's own")] = None,
    workers: Annotated[int, typer.Option(min=0, help="worker processes, 0 = one per core")] = 0,
    out: Annotated[Path | None, typer.Option(help="folder for the runs and the tables (default runs/compare-<scenario>)")] = None,
) -> None:
    """Run every attacker over seeds at one budget and write the comparison table (Markdown and CSV)."""
    from ast_toolkit.agents import AGENTS, AgentError
    from ast_toolkit.campaign import CampaignError, CampaignStopped
    from ast_toolkit.compare import Budget, run_all, summarise, write_tables

    sc = _load(scenario)
    if policy is not None:
        try:
            sc = sc.with_updates({"campaign.policy": policy})
        except ScenarioError as err:
            _fail(_flag_errors(err, "--policy"))
    names = [a.strip() for a in agents.split(",") if a.strip()]
    unknown = [a for a in names if a not in AGENTS]
    if not names or unknown:
        _fail(f"--agents {agents!r}: unknown attacker(s) {', '.join(unknown) or '(none given)'}; "
              f"allowed: {', '.join(sorted(AGENTS))}")
    out = out or Path("runs") / f"compare-{sc.name}"
    try:
        _check_out(out)
    except UsageError as err:
        _fail(str(err))
    the_budget = Budget(steps=steps) if steps is not None else Budget(episodes=budget)
    total = len(names) * seeds
    done = [0]

    def on_run(agent, seed, camp):
        done[0] += 1
        err_console.print(f"[{done[0]}/{total}] {agent} seed {seed} -> {camp.run_dir}")

    try:
        run_all(sc, names, seeds, the_budget, out, workers, on_run)
    except (CampaignError, AgentError) as err:
        _fail(str(err))
    except CampaignStopped as err:  # most episodes invalid: the comparison would compare nothing
        err_console.print(Text.assemble(("error: ", "bold red"), str(err)), highlight=False)
        raise typer.Exit(3) from None
    except KeyboardInterrupt:
        err_console.print("interrupted; run the same command again to continue where it stopped")
        raise typer.Exit(130) from None
    table = summarise(out, names, seeds)
    md, csv_path = write_tables(out, table, sc, the_budget)
    console.print(md.read_text())
    console.print(f"written: {md} and {csv_path}")


@bench_app.command("workers")
def bench_workers_cmd(
    scenario: Annotated[Path | None, typer.Argument(help=_SCENARIO_HELP)] = None,
    episodes: Annotated[int, typer.Option(min=2, help="rollouts per measurement")] = 8,
    repeats: Annotated[int, typer.Option(min=1, help="alternating repeats (medians are reported)")] = 3,
) -> None:
    """Evaluation throughput with 1 and 2 worker processes, side by side in one run."""
    sc = _load(scenario)
    from ast_toolkit.bench import bench_workers

    with console.status("measuring ..."):
        b = bench_workers(sc, episodes=episodes, repeats=repeats)
    for w, rates in sorted(b.rates.items()):
        console.print(f"{w} worker(s): {sorted(rates)[len(rates) // 2]:.2f} episodes/s (median; per repeat: "
                      f"{', '.join(f'{r:.2f}' for r in rates)})")
    console.print(f"speed-up 2 vs 1 workers (median of {repeats}): {b.speedup:.2f}x   per repeat: "
                  f"{', '.join(f'{r:.2f}' for r in b.speedups)}")


@app.command()
def replay(
    trace: Annotated[Path, typer.Argument(help="trace file (.mcap) written by a campaign or write_trace")],
) -> None:
    """Re-fly a trace from what its file holds alone and check it bit for bit.

    The scenario and the policy come from the trace's attachments and the seed from its metadata.
    Every column of the recorded data (d_deg included) and every event must match the new flight
    to the last bit: exit code 0 if they do, 1 with the first frame and column (or event) where
    they part if not, 2 if the file is not a readable trace.
    """
    from ast_toolkit.sim.replay import replay_trace
    from ast_toolkit.traces import TraceError, read_trace

    try:
        tr = read_trace(trace)
        with console.status(f"re-flying {tr.frames} frames ..."):
            result = replay_trace(tr)
    except TraceError as err:
        _fail(str(err))
    what = (f"seed {tr.seed}, policy {tr.policy_spec.get('kind')}, scenario {tr.scenario.name}"
            + (f", attacker {tr.attacker}" if tr.attacker else ""))
    if result.identical:
        console.print(
            f"{trace}: replay identical bit for bit: {tr.frames} frames x {len(tr.columns)} columns "
            f"(d_deg included) and {len(tr.events)} events ({what})", highlight=False, soft_wrap=True,
        )
        return
    console.print(Text.assemble((f"{trace}: replay differs from the record", "bold red"), f" ({what})"),
                  soft_wrap=True)
    console.print(f"d_deg: {'identical over every frame' if result.d_identical else 'differs'}", highlight=False, soft_wrap=True)
    for diff in result.differences:
        console.print(f"first difference in {diff.what}: {diff}", highlight=False, soft_wrap=True)
    for note in result.notes:
        console.print(f"note: {note}", highlight=False, soft_wrap=True)
    raise typer.Exit(1)


@app.command()
def view(
    target: Annotated[Path, typer.Argument(help="a trace file (.mcap), or a run folder (its traces/ are used)")],
    save: Annotated[Path | None, typer.Option(help="write a Rerun .rrd here instead of opening the viewer (with --all: a folder, one .rrd per trace)")] = None,
    all_traces: Annotated[bool, typer.Option("--all", help="every trace of the run folder, not only the best one")] = False,
) -> None:
    """Review traces in Rerun, with a blueprint: lane orders, d and threshold, both integrators, the
    monitor's count, u and delay, pitch rate q, height, vertical speed, pitch, lane modes and main-gear
    weight on wheels, a trip marker on every time plot, the 3D flight path with the aircraft's pose,
    and the events.

    For a run folder the best trace is shown (failures first, then the largest max d), or every
    trace with --all, each as its own recording.
    """
    import os
    import sys

    from ast_toolkit.traces import TraceError, read_trace
    from ast_toolkit.traces.view import best_trace, find_traces, save_rrd, spawn_viewer

    try:
        paths = find_traces(target)
        if not all_traces:
            paths = [best_trace(paths)]
        traces = [read_trace(p) for p in paths]
    except TraceError as err:
        _fail(str(err))
    if save is None:
        if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            _fail("no display to open the Rerun viewer on (neither DISPLAY nor WAYLAND_DISPLAY is set): "
                  "write a recording with --save OUT.rrd and open it with `rerun OUT.rrd` where there is one")
        try:
            spawn_viewer(traces)
        except RuntimeError as err:
            _fail(f"could not open the Rerun viewer ({err}); --save OUT.rrd writes the recording instead")
        console.print(f"opened {len(traces)} trace(s) in the Rerun viewer: {', '.join(str(t.path) for t in traces)}",
                      highlight=False, soft_wrap=True)
        return
    if all_traces:
        if save.exists() and not save.is_dir():
            _fail(f"--save {save}: with --all, --save names a folder (one .rrd per trace), and this is a file")
        outs = [save_rrd(t, save / f"{t.path.stem}.rrd") for t in traces]
    else:
        if save.is_dir():
            _fail(f"--save {save}: is a folder; name the .rrd file to write (or use --all)")
        outs = [save_rrd(traces[0], save)]
    for tr, out in zip(traces, outs, strict=True):
        console.print(f"{tr.path} -> {out}", highlight=False, soft_wrap=True)


@bench_app.command("trace")
def bench_trace_cmd(
    scenario: Annotated[Path | None, typer.Argument(help=_SCENARIO_HELP)] = None,
    attack: Annotated[str, typer.Option(help="scripted attack that flies the episode (bounce: a whole landing with events)")] = "bounce",
    repeats: Annotated[int, typer.Option(min=1, help="repeats (medians are reported)")] = 3,
) -> None:
    """Size, write and read time of one episode's trace, against the time to fly that episode."""
    sc = _load(scenario)
    from ast_toolkit.traces.bench import bench_trace

    try:
        policy = _build_attack(attack, [], sc.fcc.frame_s)
    except UsageError as err:
        _fail(str(err))
    with console.status("measuring ..."):
        b = bench_trace(sc, policy, repeats=repeats)
    console.print(f"episode: {attack}, {b.frames} frames, flown in {b.rollout_s:.3f} s", highlight=False)
    console.print(f"trace:   {b.size_bytes / 1e6:.2f} MB ({b.size_bytes / b.frames:.0f} bytes per frame)", highlight=False)
    console.print(f"write:   {b.write_s:.3f} s = {b.write_per_rollout:.1%} of the rollout", highlight=False)
    console.print(f"read:    {b.read_s:.3f} s (checksums, frames against the data digest)", highlight=False)

@app.command()
def report(
    runs: Annotated[list[Path], typer.Argument(help="run folder(s) (written by `ast-toolkit run`)")],
    out: Annotated[Path | None, typer.Option(help="report folder (default reports/<scenario>-<agent>)")] = None,
) -> None:
    """Write a self-contained HTML failure report, a Markdown summary and the data behind them."""
    from ast_toolkit.analysis.report import ReportError, build_report, load_run

    try:
        if out is None:
            first = load_run(runs[0])
            out = Path("reports") / f"{first.scenario.name}-{first.info['agent']}"
        with console.status("building the report ..."):
            page = build_report(runs, out)
    except ReportError as err:
        _fail(str(err))
    except OSError as err:  # the report folder cannot be written (a file in the way, no permission)
        _fail(f"--out {out}: cannot write the report ({err.strerror or err}: {err.filename or out})")
    console.print(f"report: {page}")
    console.print(f"summary: {page.parent / 'summary.md'}")


@app.command("trace")
def trace_cmd(
    run_dir: Annotated[Path, typer.Argument(metavar="RUN", help="run folder (written by `ast-toolkit run`)")],
    episode: Annotated[int, typer.Argument(min=0, metavar="EPISODE", help="episode number (the `episode` column of episodes.csv)")],
    out: Annotated[Path | None, typer.Option(help="trace file to write (default RUN/traces/episode-<N>.mcap)")] = None,
) -> None:
    """Re-fly one episode of a run folder into a trace (.mcap) that `ast-toolkit replay` checks.

    The scenario is the run folder's scenario.toml, the seed the episode's row of episodes.csv and
    the policy the candidate's spec (candidates.jsonl; in older folders best.json or the episode's
    own trace). Exit code 1 if the flight differs from what episodes.csv recorded for it.
    """
    import csv
    import json

    from ast_toolkit.policies import PolicySpecError, policy_from_spec
    from ast_toolkit.runfolder import find_candidate
    from ast_toolkit.sim.core import rollout
    from ast_toolkit.traces import TraceError, read_trace, write_trace

    for name in ("scenario.toml", "episodes.csv"):
        if not (run_dir / name).is_file():
            _fail(f"{run_dir}: not a run folder ({name} missing)")
    sc = _load(run_dir / "scenario.toml")
    try:
        with (run_dir / "episodes.csv").open(newline="") as f:
            rows = {r.get("episode"): r for r in csv.DictReader(f)}
    except (OSError, UnicodeDecodeError, csv.Error) as err:
        _fail(f"{run_dir / 'episodes.csv'}: cannot read ({err})")
    row = rows.get(str(episode))
    if row is None:
        _fail(f"{run_dir / 'episodes.csv'}: no episode {episode} (it holds {len(rows)} episodes)")
    try:
        seed = int(row["seed"])
    except (KeyError, TypeError, ValueError):
        _fail(f"{run_dir / 'episodes.csv'}: episode {episode}: seed {row.get('seed')!r} is not an integer")
    found = find_candidate(run_dir, episode)
    if found is not None:
        spec = found["policy"]
    elif row.get("trace"):
        try:
            spec = read_trace(run_dir / row["trace"]).policy_spec
        except TraceError as err:
            _fail(str(err))
    else:
        _fail(f"{run_dir}: episode {episode}'s policy is not in the run folder (no candidates.jsonl entry: a folder "
              "written before that file keeps only its best candidates in best.json and its traced episodes)")
    if found is not None and int(found.get("seed", seed)) != seed:
        _fail(f"{run_dir}: episode {episode}: candidates.jsonl's seed {found.get('seed')} differs from episodes.csv's "
              f"{seed}")
    try:
        policy = policy_from_spec(spec)
    except PolicySpecError as err:
        _fail(f"{run_dir}: episode {episode}: {err}")
    out = out or run_dir / "traces" / f"episode-{episode:07d}.mcap"
    if out.exists():
        _fail(f"--out {out}: exists (the campaign's own trace of this episode?); name another file with --out")
    attacker = ""
    try:
        attacker = str(json.loads((run_dir / "run.json").read_text()).get("agent", ""))
    except (OSError, ValueError, AttributeError):
        pass
    with console.status(f"re-flying episode {episode} (seed {seed}) ..."):
        ep = rollout(policy, sc, seed)
        try:
            write_trace(out, ep, sc, spec, seed=seed, attacker=attacker,
                        extra_metadata={"run": str(run_dir), "episode": episode})
        except OSError as err:
            _fail(f"--out {out}: cannot write ({err.strerror or err}: {err.filename or out})")
    console.print(f"episode {episode} (seed {seed}): {ep.end_reason} after {ep.duration_s:.2f} s, max d "
                  f"{ep.max_d_deg:.3f} deg, failures: {', '.join(ep.failures) or 'none'}", highlight=False, soft_wrap=True)
    console.print(f"trace: {out}  (check it: ast-toolkit replay {out})", highlight=False, soft_wrap=True)
    recorded = row.get("max_d_deg", "")
    if recorded and float(recorded) != ep.max_d_deg:
        err_console.print(f"warning: the re-flown episode differs from {run_dir / 'episodes.csv'}: max d "
                          f"{ep.max_d_deg!r} deg, recorded {recorded} deg")
        raise typer.Exit(1)
@bench_app.command("ray")
def bench_ray_cmd(
    scenario: Annotated[Path | None, typer.Argument(help=_SCENARIO_HELP)] = None,
    episodes: Annotated[int, typer.Option(min=1, help="rollouts per measurement")] = 16,
    repeats: Annotated[int, typer.Option(min=1, help="alternating repeats (medians are reported)")] = 3,
    workers: Annotated[int, typer.Option(min=1, help="worker processes, and Ray actors")] = 2,
    address: Annotated[str | None, typer.Option(help="Ray cluster to join, HOST:PORT or auto (default: a local Ray instance)")] = None,
) -> None:
    """Evaluation throughput on Ray actors against worker processes, same workers, one run."""
    sc = _load(scenario)
    from ast_toolkit.bench import bench_ray
    from ast_toolkit.tasks import EvaluatorError

    try:
        with console.status("measuring ..."):
            b = bench_ray(sc, episodes=episodes, repeats=repeats, workers=workers, address=address)
    except EvaluatorError as err:
        _fail(str(err))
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


@scenario_app.command("init")
def scenario_init(
    files: Annotated[list[Path], typer.Argument(help="scenario file(s) to write, e.g. my_scenario.toml")],
    force: Annotated[bool, typer.Option(help="overwrite a file that exists")] = False,
) -> None:
    """Write the documented default scenario: every key with its meaning, unit, range and default.

    The text is generated from the scenario models (ast_toolkit/scenario.py), so it is also how the
    repository's scenarios/a320_landing.toml and the packaged copy are regenerated after a key
    changes: ast-toolkit scenario init --force scenarios/a320_landing.toml ast_toolkit/data/a320_landing.toml
    """
    from ast_toolkit.fileio import atomic_write_text
    from ast_toolkit.scenario import default_scenario_toml

    for path in files:
        if path.exists() and not force:
            _fail(f"{path}: exists already; --force overwrites it")
        if path.is_dir():
            _fail(f"{path}: is a folder; name the scenario file to write")
        if not path.parent.is_dir():
            _fail(f"{path}: cannot be written ({path.parent} is not a folder)")
    text = default_scenario_toml()
    for path in files:
        try:
            atomic_write_text(path, text)
        except OSError as err:
            _fail(f"{path}: cannot be written ({err.strerror or err})")
        console.print(f"written: {path}", highlight=False, soft_wrap=True)


@scenario_app.command("check")
def scenario_check(
    file: Annotated[Path, typer.Argument(help="scenario TOML file to validate")],
) -> None:
    """Validate a scenario file without flying it: exit 0 with one OK line, or 2 with the error."""
    sc = _load(file)
    console.print(f"{file}: OK (scenario {sc.name!r}: every key known, typed and in range)",
                  highlight=False, soft_wrap=True)


def main() -> None:
    app()


if __name__ == "__main__":
    main()
