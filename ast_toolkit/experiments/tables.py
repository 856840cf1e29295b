"""The cells of the experiments' tables: CSV through the run folder's cell text, Markdown for people."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from ast_toolkit.runfolder import csv_text, fmt


def csv_of(columns: Sequence[str], rows: Sequence[Mapping[str, Any]]) -> str:
    """A table as CSV text, header first: each row's ``columns`` (a missing one empty) as
    :func:`~ast_toolkit.runfolder.fmt` writes cells (None empty, floats losslessly)."""
    return csv_text(tuple(columns), [{k: fmt(row.get(k)) for k in columns} for row in rows])


def cell(value: Any, digits: int = 1) -> str:
    """A value in a Markdown table: None (and a float that is not finite) ``-``, a float with
    ``digits`` decimals, anything else as ``str`` writes it."""
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.{digits}f}" if math.isfinite(value) else "-"
    return str(value)
