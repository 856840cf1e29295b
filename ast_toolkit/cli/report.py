"""``ast-toolkit report``: the HTML failure report of run folders."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ast_toolkit.cli.common import console, fail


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
        fail(str(err))
    except OSError as err:  # the report folder cannot be written (a file in the way, no permission)
        fail(f"--out {out}: cannot write the report ({err.strerror or err}: {err.filename or out})")
    console.print(f"report: {page}")
    console.print(f"summary: {page.parent / 'summary.md'}")
