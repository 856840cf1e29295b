"""``ast-toolkit run`` and ``ast-toolkit compare``: search campaigns, with a progress bar, the
signals handled and the run folder resumable."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table
from rich.text import Text

from ast_toolkit.cli.common import (
    SCENARIO_HELP,
    UsageError,
    console,
    err_console,
    fail,
    load,
    parse_param,
    preflight,
    warn,
)
from ast_toolkit.scenario import DEFAULT_SCENARIO_PATH, Scenario, ScenarioError


def run(
    scenario: Annotated[Path | None, typer.Argument(help=SCENARIO_HELP + "; not with --resume")] = None,
    agent: Annotated[str | None, typer.Option(help="attacker (overrides campaign.agent); see `ast-toolkit agents`")] = None,
    budget: Annotated[int | None, typer.Option(min=0, help="budget in episodes (overrides campaign.episodes)")] = None,
    seed: Annotated[int | None, typer.Option(min=0, help="campaign seed (overrides campaign.seed)")] = None,
    workers: Annotated[int | None, typer.Option(min=0, help="worker processes (Ray actors), 0 = one per core")] = None,
    policy: Annotated[str | None, typer.Option(help="candidate parameterisation: mlp, linear, fourier, tone, event (not for the portfolio, the default attacker: each arm names its own)")] = None,
    out: Annotated[Path | None, typer.Option(help="run folder (default runs/<scenario>-<agent>-seed<N>)")] = None,
    param: Annotated[list[str] | None, typer.Option(help="attacker hyper-parameter KEY=VALUE, repeatable")] = None,
    resume: Annotated[Path | None, typer.Option(help="continue the interrupted run in this folder")] = None,
    backend: Annotated[str | None, typer.Option(help="where rollouts fly: process, serial or ray (overrides campaign.backend)")] = None,
    address: Annotated[str | None, typer.Option(help="Ray cluster to join, HOST:PORT or auto (with --backend ray; default: a local Ray instance)")] = None,
) -> None:
    """Run a search campaign from the campaign section of a scenario file (flags override it)."""
    from ast_toolkit.agents.base import AgentError
    from ast_toolkit.campaign import CampaignError
    from ast_toolkit.evaluation.base import EvaluatorError

    evaluator = None
    try:
        where = {key: value for key, value in (("campaign.workers", workers), ("campaign.backend", backend),
                                                ("campaign.address", address)) if value is not None}
        if resume is not None:
            if scenario is not None or agent is not None or seed is not None or param or policy:
                raise UsageError("--resume takes the run's own scenario: give only --budget, --workers, --backend "
                                 "and --address with it")
            camp = _resume(resume, where, budget, address)
        else:
            updates = dict(where)
            for key, value in (("agent", agent), ("episodes", budget), ("seed", seed), ("policy", policy)):
                if value is not None:
                    updates[f"campaign.{key}"] = value
            evaluator, camp = _start(scenario, updates, param or [], out, address)
    except (UsageError, CampaignError, AgentError, EvaluatorError) as err:
        if evaluator is not None:
            evaluator.close()
        fail(str(err))
    try:
        info = _run_campaign(camp, f"{camp.scenario.campaign.agent}")
    finally:
        if evaluator is not None:
            evaluator.close()
    _print_run(info, camp.run_dir, camp.rows)


def _resume(resume: Path, where: dict, budget: int | None, address: str | None):
    """The interrupted campaign in ``resume``, with the flags' updates, checked before it flies."""
    from ast_toolkit.campaign import Campaign, CampaignError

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
    preflight(camp.scenario, resume / "scenario.toml")
    return camp


def _start(scenario: Path | None, updates: dict, params: list[str], out: Path | None, address: str | None):
    """A new campaign of ``scenario`` with the flags' updates, checked before it flies: (its
    evaluator, the campaign). The backend starts before the run folder is written: a cluster out of
    reach leaves nothing behind; the evaluator is closed when the campaign cannot start."""
    from ast_toolkit.agents.base import AgentParamsError
    from ast_toolkit.campaign import Campaign
    from ast_toolkit.evaluation.local import make_evaluator

    sc = load(scenario)
    if params:
        updates["campaign.params"] = {**sc.campaign.params, **_campaign_params(params)}
    try:
        sc = sc.with_updates(updates, str(scenario or DEFAULT_SCENARIO_PATH)) if updates else sc
    except ScenarioError as err:  # a flag's value the scenario rules refuse
        raise UsageError(_flag_errors(err, str(scenario or DEFAULT_SCENARIO_PATH))) from None
    _check_address(sc, address)
    preflight(sc, scenario or DEFAULT_SCENARIO_PATH)
    c = sc.campaign
    run_dir = out or Path("runs") / f"{sc.name}-{c.agent}-seed{c.seed}"
    _check_out(run_dir, run_folder=True)
    evaluator = make_evaluator(sc, c.workers, c.backend, c.address)
    try:
        camp = Campaign.start(sc, run_dir, evaluator)
    except BaseException as err:
        evaluator.close()
        if isinstance(err, OSError):
            raise UsageError(f"--out {run_dir}: cannot write the run folder ({err.strerror or err})") from None
        if isinstance(err, AgentParamsError):  # its hyper-parameters: the file's campaign.params and --param
            raise UsageError(f"{scenario or DEFAULT_SCENARIO_PATH}{' with --param' if params else ''}: {err}") from None
        raise
    return evaluator, camp


def _check_address(sc: Scenario, address: str | None) -> None:
    if address is not None and sc.campaign.backend != "ray":
        raise UsageError(f"--address {address}: a Ray cluster's address, used with --backend ray only "
                         f"(the campaign's backend is {sc.campaign.backend!r})")


def _campaign_params(items: list[str]) -> dict[str, object]:
    return dict(parse_param(item, "an attacker hyper-parameter") for item in items)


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
            value = f"={p.shown}" if p.shown else ""
            lines.append(f"--param {p.key.removeprefix('campaign.params.')}{value}: {p.what}")
        else:
            lines.append(f"{flag} {p.shown}: {p.what} ({p.key})")
    return "\n".join(lines) or str(err)


def _check_out(out: Path, run_folder: bool = False) -> None:
    """A folder that can be written: a folder or a path that can be created as one. With
    ``run_folder``, a new run's: a new folder, an empty one, or one holding a run (which
    :meth:`Campaign.start` refuses, or takes over when that run failed before its first generation)."""
    from ast_toolkit.runfolder import holds_run

    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: exists and is not a folder; name a folder for the run")
    if run_folder and out.is_dir() and not holds_run(out) and any(out.iterdir()):
        raise UsageError(f"--out {str(out) or '.'}: a folder that holds files but no run; a new run writes only into "
                         "a new or empty folder (name another --out)")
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
    from ast_toolkit.evaluation.base import EvaluatorError

    c = camp.scenario.campaign
    # The bar counts the budget that applies: episodes, or simulated seconds (an environment-step
    # budget is one in simulated seconds).
    by_episodes = bool(c.episodes) or not c.sim_seconds
    total = float(c.episodes) if by_episodes else c.sim_seconds
    unit = "episodes" if by_episodes else "simulated s"
    done = {"episodes": camp.state.episodes_used, "sim_s": camp.state.sim_seconds_used}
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
        warn(message)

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
                fail(str(err))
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


def _trips_by_mechanism(rows: list[dict[str, str]]) -> str:
    """The monitor trips of the episodes table counted by their root-cause mechanism, most first."""
    counts: dict[str, int] = {}
    for row in rows:
        if row.fired("monitor_trip"):  # invalid episodes are never failures
            name = row.get("mechanism") or "not named"
            counts[name] = counts.get(name, 0) + 1
    return ", ".join(f"{n} {name}" for name, n in sorted(counts.items(), key=lambda kv: (-kv[1], kv[0]))) or "none"


def _print_run(info: dict, run_dir: Path, rows: list[dict[str, str]]) -> None:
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
    table.add_row("trips by mechanism", _trips_by_mechanism(rows))
    table.add_row("episodes with a failure", str(info["failures"]))
    ft = info["first_trip"]
    table.add_row("first trip", "none" if ft is None else
                  f"episode {ft['episode']} ({ft['episodes']} episodes, {ft['sim_seconds']:,.0f} s simulated)")
    console.print(table)


def compare(
    scenario: Annotated[Path | None, typer.Argument(help=SCENARIO_HELP)] = None,
    agents: Annotated[str, typer.Option(help="comma-separated attackers, e.g. random,cem,cmaes,fd,ars")] = "random,cem,cmaes,fd,ars",
    seeds: Annotated[int, typer.Option(min=1, help="campaign seeds per attacker (0 .. N-1)")] = 5,
    budget: Annotated[int, typer.Option(min=1, help="episodes per campaign")] = 200,
    steps: Annotated[int | None, typer.Option(min=1, help="budget in environment steps (frames) per campaign instead of episodes")] = None,
    policy: Annotated[str | None, typer.Option(help="one parameterisation for every attacker (mlp, linear, fourier, tone, event); default: each attacker's own")] = None,
    workers: Annotated[int, typer.Option(min=0, help="worker processes, 0 = one per core")] = 0,
    out: Annotated[Path | None, typer.Option(help="folder for the runs and the tables (default runs/compare-<scenario>)")] = None,
) -> None:
    """Run every attacker over seeds at one budget and write the comparison table (Markdown and CSV)."""
    from ast_toolkit.agents import AgentError
    from ast_toolkit.campaign import CampaignError, CampaignStopped
    from ast_toolkit.experiments.compare import requirements_table, run_all, summarise, write_tables
    from ast_toolkit.experiments.runner import Budget, check_agents

    sc = load(scenario)
    if policy is not None:
        try:
            sc = sc.with_updates({"campaign.policy": policy})
        except ScenarioError as err:
            fail(_flag_errors(err, "--policy"))
    names = [a.strip() for a in agents.split(",") if a.strip()]
    try:
        check_agents(names, agents)
    except AgentError as err:
        fail(str(err))
    out = out or Path("runs") / f"compare-{sc.name}"
    try:
        _check_out(out)
    except UsageError as err:
        fail(str(err))
    the_budget = Budget(steps=steps) if steps is not None else Budget(episodes=budget)
    total = len(names) * seeds
    done = [0]

    def on_run(agent, seed, camp):
        done[0] += 1
        err_console.print(f"[{done[0]}/{total}] {agent} seed {seed} -> {camp.run_dir}")

    try:
        run_all(sc, names, seeds, the_budget, out, workers, on_run)
    except (CampaignError, AgentError) as err:
        fail(str(err))
    except CampaignStopped as err:  # most episodes invalid: the comparison would compare nothing
        err_console.print(Text.assemble(("error: ", "bold red"), str(err)), highlight=False)
        raise typer.Exit(3) from None
    except KeyboardInterrupt:
        err_console.print("interrupted; run the same command again to continue where it stopped")
        raise typer.Exit(130) from None
    table = summarise(out, names, seeds)
    req_names = tuple(r.name for r in sc.requirements)
    md, csv_path = write_tables(out, table, sc, the_budget, requirements_table(out, names, seeds, req_names))
    console.print(md.read_text())
    console.print(f"written: {md} and {csv_path}")
