"""``ast-toolkit simulate``: fly one episode and print what happened."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from ast_toolkit.cli.common import SCENARIO_HELP, UsageError, build_attack, console, fail, load, preflight
from ast_toolkit.scenario import Scenario


def simulate(
    scenario: Annotated[Path | None, typer.Argument(help=SCENARIO_HELP)] = None,
    seed: Annotated[int, typer.Option(min=0, help="episode seed (an integer >= 0)")] = 0,
    attack: Annotated[str | None, typer.Option(help="scripted attack: constant, sine, chirp, bangbang, noise, integrator, bounce (default: nominal)")] = None,
    param: Annotated[list[str] | None, typer.Option(help="attack parameter KEY=VALUE, repeatable (e.g. delay=1 amplitude=0.5)")] = None,
) -> None:
    """Fly one episode, nominal or under a scripted attack, and print what happened."""
    sc = load(scenario)
    from ast_toolkit.policies import NOMINAL
    from ast_toolkit.sim.core import rollout

    if attack is None and param:
        fail("--param needs --attack")
    try:
        preflight(sc, scenario)
        policy = NOMINAL if attack is None else build_attack(attack, param or [], sc.fcc.frame_s)
    except UsageError as err:
        fail(str(err))
    ep = rollout(policy, sc, seed)
    console.print(_episode_table(ep, sc, f"{sc.name}: {'nominal' if attack is None else attack} (seed {seed})"))
    if sc.requirements and ep.valid:
        from ast_toolkit.requirements import Requirements

        for v in Requirements(sc.requirement_specs()).evaluate_episode(ep):
            verdict = (f"FALSIFIED at t = {v.time_s:.2f} s by {v.decided_by}" if v.falsified else "satisfied")
            console.print(f"requirement {v.name}: robustness {v.robustness:.4g}, {verdict}", highlight=False,
                          soft_wrap=True)
    trip = ep.oracles["monitor_trip"]
    if trip is not None:
        ev = trip.evidence
        gap = ev["integrator_gap_deg"]
        modes = ("" if ev["com_mode"] is None and ev["mon_mode"] is None else
                 f"; modes COM {ev['com_mode'] or 'not exposed'} / MON {ev['mon_mode'] or 'not exposed'}")
        console.print(
            f"monitor trip: d = {ev['d_deg']:.3f} deg > {ev['threshold_deg']:g} deg for {ev['confirm_frames']} frames"
            f"{modes}; integrator gap " + (f"{gap:.3f} deg" if gap == gap else "not exposed")
        )


def _episode_table(ep, sc: Scenario, title: str) -> Table:
    """One episode's summary: end, touchdown, bounces, max d, the oracles that fired."""
    table = Table(title=title, show_header=False)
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
    fired = [f"{name} at {ep.oracles[name].time_s:.2f} s" for name in ep.failures if name in ep.oracles]
    table.add_row("oracles fired", ", ".join(fired) if fired else "none")
    if not ep.valid:
        table.add_row("INVALID", f"simulation fault at {ep.oracles['sim_fault'].time_s:.2f} s: not a finding")
    return table
