"""``ast-toolkit report``: a self-contained HTML page, a Markdown summary and the data behind them.

What a reviewer files: what was tested (scenario, attacker, budget, seeds, versions), how often each
oracle fired, the best d, the effort to the first trip and to the first failure of any oracle, the
learning curves, every failing episode with its mechanism and how to reproduce it, a time-series
figure of each mechanism's representative around its trip, and two PCA views of the saved
episodes (the traces: every failure traced and the best of each generation), over the frequency
spectra of the actions and over the most rewarding states of each episode, each with its
explained-variance shares and its top loadings, the failures marked by mechanism
(:mod:`ast_toolkit.measures.mechanism`).

Every failing episode is named by its trip's root cause, the counterfactual attribution of
:mod:`ast_toolkit.measures.attribution`, which the episodes table records for every tripped episode,
traced or not; older run folders as :mod:`~ast_toolkit.analysis.rundata` says. The ``replay``,
``view`` and ``trace`` commands name the run folder as it was given to ``ast-toolkit run``
(``run.json``'s ``run_dir``), so they work from the folder the campaign was started in.

The report is built in four steps, one module each: :mod:`~ast_toolkit.analysis.rundata` reads
the run folders, :mod:`~ast_toolkit.analysis.contents` computes what the report holds (drawing
its figures with :mod:`~ast_toolkit.analysis.figures`), :mod:`~ast_toolkit.analysis.tables`
builds its tables and texts once, and :mod:`~ast_toolkit.analysis.writers` writes them as
Markdown and as HTML. This module runs the steps and writes ``data/``; the names the command line
and the tests use are here too.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any

from ast_toolkit.analysis.contents import Report, report_contents
from ast_toolkit.analysis.figures import PAGE_WIDTH_PX, SERIES, SERIES_UNITS
from ast_toolkit.analysis.rundata import UNKNOWN, Failure, ReportError, RunData, load_run
from ast_toolkit.analysis.tables import page
from ast_toolkit.analysis.writers import render_html, render_markdown
from ast_toolkit.fileio import atomic_write_bytes, atomic_write_text

__all__ = ["PAGE_WIDTH_PX", "SERIES", "UNKNOWN", "Failure", "Report", "ReportError", "RunData", "build_report",
           "load_run"]


def build_report(run_dirs: list[str | Path], out: str | Path) -> Path:
    """Write ``index.html``, ``summary.md`` and ``data/`` for the runs into ``out``; return the page.

    Raises:
        ReportError: no run folder given, or one that cannot be read (naming the file).
    """
    runs = [load_run(p) for p in run_dirs]
    if not runs:
        raise ReportError("no run folder given")
    out = Path(out)
    report = report_contents(runs)
    write_data(report, out / "data")
    contents = page(report)
    atomic_write_text(out / "summary.md", render_markdown(contents))
    index = out / "index.html"
    atomic_write_text(index, render_html(contents, report.figures))
    return index


def write_data(report: Report, data_dir: Path) -> None:
    """``data/``: the numbers behind every table and figure (JSON and CSV), and the figures (PNG)."""
    for m in report.mechanism_data:
        _write_csv(data_dir / f"{m.name}.csv", [dict(zip(SERIES, vals, strict=True))
                                                for vals in zip(*(m.series[s] for s in SERIES), strict=True)])
        atomic_write_text(data_dir / f"{m.name}.json", json.dumps(
            {**m.record, "units": SERIES_UNITS, "series": {k: v.tolist() for k, v in m.series.items()}}) + "\n")
    data = {"overview": report.overview, "failures": report.failures, "learning_curves": report.curves,
            "pca": report.pca_views, "clusters": report.clusters,
            "figures": {name: fig.record() for name, fig in report.figures.items()}}
    for name, value in data.items():
        atomic_write_text(data_dir / f"{name}.json", json.dumps(value, indent=1, default=str) + "\n")
    _write_csv(data_dir / "overview.csv", report.overview)
    _write_csv(data_dir / "learning_curves.csv", report.curves)
    _write_csv(data_dir / "failures.csv", report.failures)
    for name, fig in report.figures.items():
        atomic_write_bytes(data_dir / f"{name}.png", fig.png)
    if report.requirements:
        _write_csv(data_dir / "requirements.csv", report.requirements)


def _write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    if not rows:
        atomic_write_text(path, "")
        return
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    w.writeheader()
    w.writerows({k: json.dumps(v) if isinstance(v, dict) else ("" if v is None else v) for k, v in row.items()}
                for row in rows)
    atomic_write_text(path, buf.getvalue())
