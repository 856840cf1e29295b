"""The run tables (episodes.csv, generations.csv): cells as text, one reader that checks them, and
the typed view of an episode's row."""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

from ast_toolkit.fileio import atomic_write_text
from ast_toolkit.runfolder.schema import (
    EPISODE_COLUMNS,
    EPISODE_REQUIRED,
    EPISODES_FILE,
    GENERATION_COLUMNS,
    GENERATION_REQUIRED,
    GENERATIONS_FILE,
    RunFolderError,
)


def fmt(value: Any) -> str:
    """A value as a table cell: None empty, floats by repr (losslessly), booleans 1 and 0."""
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, bool):
        return "1" if value else "0"
    return str(value)


def csv_text(columns: tuple[str, ...], rows: list[dict[str, str]]) -> str:
    """A table as CSV text, header first."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    return buf.getvalue()


def read_csv(path: Path) -> list[dict[str, str]]:
    """The rows of a table written by :func:`write_tables` (an OSError if it cannot be opened)."""
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def read_table(path: Path, required: tuple[str, ...]) -> tuple[list[dict[str, str]], list[str]]:
    """The rows and column names of a run table; :class:`RunFolderError` when unreadable or a
    column of ``required`` is missing."""
    try:
        with path.open(newline="") as f:
            reader = csv.DictReader(f)
            rows = list(reader)
            names = list(reader.fieldnames or [])
    except (OSError, UnicodeDecodeError, csv.Error) as err:
        raise RunFolderError(f"{path}: cannot read ({err})") from None
    missing = [c for c in required if c not in names]
    if missing:
        raise RunFolderError(f"{path}: not a run table (columns missing: {', '.join(missing)})")
    return rows, names


def check_cells(path: Path, rows: list[dict[str, str]], integers: Iterable[str] = (),
                numbers: Iterable[str] = ()) -> None:
    """Refuse a table whose ``integers`` columns do not all hold integers, or whose ``numbers``
    columns hold anything but finite numbers or empty cells (a row cut short has empty ones too).

    Raises:
        RunFolderError: naming the file, the line, the column and the value.
    """
    integers, numbers = tuple(integers), tuple(numbers)
    for line, row in enumerate(rows, start=2):  # line 1 is the header
        for key in integers:
            value = row.get(key)
            if value is None or not value.lstrip("-").isdigit():
                raise RunFolderError(f"{path}: line {line}: {key} is {value!r}, expected an integer")
        for key in numbers:
            value = row.get(key)
            if value:
                try:
                    ok = math.isfinite(float(value))
                except ValueError:
                    ok = False
                if not ok:
                    raise RunFolderError(f"{path}: line {line}: {key} is {value!r}, expected a finite number")


def read_episodes(run_dir: Path) -> tuple[list[EpisodeRow], list[str]]:
    """episodes.csv's rows (:class:`EpisodeRow`) and column names (:func:`read_table`)."""
    rows, names = read_table(Path(run_dir) / EPISODES_FILE, EPISODE_REQUIRED)
    return [EpisodeRow(r) for r in rows], names


def read_generations(run_dir: Path) -> list[dict[str, str]]:
    """generations.csv's rows (:func:`read_table`)."""
    return read_table(Path(run_dir) / GENERATIONS_FILE, GENERATION_REQUIRED)[0]


def write_tables(run_dir: Path, episodes: list[dict[str, str]], generations: list[dict[str, str]],
                 episode_columns: tuple[str, ...] = EPISODE_COLUMNS) -> None:
    """episodes.csv (``episode_columns``: EPISODE_COLUMNS and the scenario's requirement columns)
    and generations.csv."""
    atomic_write_text(run_dir / EPISODES_FILE, csv_text(episode_columns, episodes))
    atomic_write_text(run_dir / GENERATIONS_FILE, csv_text(GENERATION_COLUMNS, generations))


class EpisodeRow(Mapping[str, str]):
    """One row of episodes.csv: its cells as written (text, a read-only mapping, so it writes back
    unchanged) and typed views of the columns every reader asks about. Read a folder's with
    :func:`read_episodes`; the campaign keeps its own rows as these too.

    Args:
        cells: column name -> cell text (an empty cell is ``""``; a row cut short has ``None``).
    """

    __slots__ = ("_cells",)

    def __init__(self, cells: Mapping[str, str]):
        self._cells = cells

    def __getitem__(self, key: str) -> str:
        return self._cells[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._cells)

    def __len__(self) -> int:
        return len(self._cells)

    def __repr__(self) -> str:
        return f"EpisodeRow(episode={self._cells.get('episode')!r}, valid={self.valid})"

    @property
    def valid(self) -> bool:
        """Whether the episode is valid (an invalid one is never a finding)."""
        return self._cells.get("valid") == "1"

    @property
    def episode(self) -> int:
        return int(self._cells["episode"])

    @property
    def generation(self) -> int:
        return int(self._cells["generation"])

    @property
    def seed(self) -> int:
        return int(self._cells["seed"])

    @property
    def trace(self) -> str | None:
        """The trace's path relative to the run folder, None when the episode was not traced."""
        return self._cells.get("trace") or None

    def number(self, key: str) -> float | None:
        """The cell ``key`` as a float, None when empty or absent."""
        value = self._cells.get(key)
        return float(value) if value else None

    def fired(self, oracle: str) -> bool:
        """Whether ``oracle`` fired in a valid episode (its ``<oracle>_s`` cell is set)."""
        return self.valid and bool(self._cells.get(f"{oracle}_s"))

