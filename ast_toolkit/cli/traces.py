"""``ast-toolkit replay``, ``view`` and ``trace``: check a trace bit for bit, review traces in Rerun,
re-fly a run folder's episode into a trace."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.text import Text

from ast_toolkit.cli.common import UsageError, console, err_console, fail, load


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
        fail(str(err))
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
        fail(str(err))
    if save is None:
        if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            fail("no display to open the Rerun viewer on (neither DISPLAY nor WAYLAND_DISPLAY is set): "
                  "write a recording with --save OUT.rrd and open it with `rerun OUT.rrd` where there is one")
        try:
            spawn_viewer(traces)
        except RuntimeError as err:
            fail(f"could not open the Rerun viewer ({err}); --save OUT.rrd writes the recording instead")
        console.print(f"opened {len(traces)} trace(s) in the Rerun viewer: {', '.join(str(t.path) for t in traces)}",
                      highlight=False, soft_wrap=True)
        return
    if all_traces and save.exists() and not save.is_dir():
        fail(f"--save {save}: with --all, --save names a folder (one .rrd per trace), and this is a file")
    if not all_traces and save.is_dir():
        fail(f"--save {save}: is a folder; name the .rrd file to write (or use --all)")
    try:
        outs = ([save_rrd(t, save / f"{t.path.stem}.rrd") for t in traces] if all_traces
                else [save_rrd(traces[0], save)])
    except OSError as err:  # a file where a folder should be, no such place, no permission
        fail(f"--save {save}: cannot write the recording ({err.strerror or err}: {err.filename or save})")
    for tr, out in zip(traces, outs, strict=True):
        console.print(f"{tr.path} -> {out}", highlight=False, soft_wrap=True)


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
    from ast_toolkit.policies import PolicySpecError, policy_from_spec
    from ast_toolkit.runfolder import RunFolderError, check_no_links
    from ast_toolkit.sim.core import rollout
    from ast_toolkit.traces import write_trace

    for name in ("scenario.toml", "episodes.csv"):
        if not (run_dir / name).is_file():
            fail(f"{run_dir}: not a run folder ({name} missing)")
    try:
        check_no_links(run_dir)
    except RunFolderError as err:
        fail(str(err))
    sc = load(run_dir / "scenario.toml")
    try:
        row, seed = _episode_row(run_dir, episode)
        spec = _episode_spec(run_dir, episode, row, seed)
    except UsageError as err:
        fail(str(err))
    try:
        policy = policy_from_spec(spec)
    except PolicySpecError as err:
        fail(f"{run_dir}: episode {episode}: {err}")
    out = out or run_dir / "traces" / f"episode-{episode:07d}.mcap"
    if out.exists():
        fail(f"--out {out}: exists (the campaign's own trace of this episode?); name another file with --out")
    with console.status(f"re-flying episode {episode} (seed {seed}) ..."):
        ep = rollout(policy, sc, seed)
        if ep.frames == 0:
            fail(f"{run_dir}: episode {episode} (seed {seed}) has no frame to trace: it is invalid from its "
                 f"start ({ep.invalid_reason}); nothing written")
        try:
            write_trace(out, ep, sc, spec, seed=seed, attacker=_attacker_of(run_dir),
                        extra_metadata={"run": str(run_dir), "episode": episode})
        except OSError as err:
            fail(f"--out {out}: cannot write ({err.strerror or err}: {err.filename or out})")
    console.print(f"episode {episode} (seed {seed}): {ep.end_reason} after {ep.duration_s:.2f} s, max d "
                  f"{ep.max_d_deg:.3f} deg, failures: {', '.join(ep.failures) or 'none'}", highlight=False, soft_wrap=True)
    console.print(f"trace: {out}  (check it: ast-toolkit replay {out})", highlight=False, soft_wrap=True)
    recorded = row.get("max_d_deg", "")
    if recorded and float(recorded) != ep.max_d_deg:
        err_console.print(f"warning: the re-flown episode differs from {run_dir / 'episodes.csv'}: max d "
                          f"{ep.max_d_deg!r} deg, recorded {recorded} deg")
        raise typer.Exit(1)


def _episode_row(run_dir: Path, episode: int) -> tuple[dict[str, str], int]:
    """The episode's row of the run folder's episodes.csv, and its seed.

    Raises:
        UsageError: episodes.csv cannot be read, has no such episode, or its seed is not an integer.
    """
    import csv

    try:
        with (run_dir / "episodes.csv").open(newline="") as f:
            rows = {r.get("episode"): r for r in csv.DictReader(f)}
    except (OSError, UnicodeDecodeError, csv.Error) as err:
        raise UsageError(f"{run_dir / 'episodes.csv'}: cannot read ({err})") from None
    row = rows.get(str(episode))
    if row is None:
        raise UsageError(f"{run_dir / 'episodes.csv'}: no episode {episode} (it holds {len(rows)} episodes)")
    try:
        return row, int(row["seed"])
    except (KeyError, TypeError, ValueError):
        raise UsageError(f"{run_dir / 'episodes.csv'}: episode {episode}: seed {row.get('seed')!r} is not an "
                         "integer") from None


def _episode_spec(run_dir: Path, episode: int, row: dict[str, str], seed: int) -> dict:
    """The policy spec the episode flew: its candidate's (candidates.jsonl), else its own trace's.

    Raises:
        UsageError: the run folder does not hold it, or candidates.jsonl's seed is not the row's.
    """
    from ast_toolkit.runfolder import find_candidate
    from ast_toolkit.traces import TraceError, read_trace

    found = find_candidate(run_dir, episode)
    if found is not None:
        spec = found["policy"]
    elif row.get("trace"):
        try:
            spec = read_trace(run_dir / row["trace"]).policy_spec
        except TraceError as err:
            raise UsageError(str(err)) from None
    else:
        raise UsageError(f"{run_dir}: episode {episode}'s policy is not in the run folder (no candidates.jsonl entry: "
                         "a folder written before that file keeps only its best candidates in best.json and its traced "
                         "episodes)")
    if found is not None and int(found.get("seed", seed)) != seed:
        raise UsageError(f"{run_dir}: episode {episode}: candidates.jsonl's seed {found.get('seed')} differs from "
                         f"episodes.csv's {seed}")
    return spec


def _attacker_of(run_dir: Path) -> str:
    """The attacker named in the run folder's run.json ("" when it cannot be read)."""
    import json

    try:
        return str(json.loads((run_dir / "run.json").read_text()).get("agent", ""))
    except (OSError, ValueError, AttributeError):
        return ""
