"""The append-only logs: history.jsonl (the attacker's history, one line a generation) and
candidates.jsonl (every episode's policy spec), appended and fsynced once a generation."""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from ast_toolkit.fileio import atomic_write_text
from ast_toolkit.runfolder.schema import BEST_FILE, CANDIDATES_FILE, HISTORY_FILE, RunFolderError


def _append(path: Path, data: bytes) -> None:
    with path.open("ab") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())


def append_history(run_dir: Path, line: dict[str, Any]) -> None:
    """Append one generation's line to history.jsonl (fsynced)."""
    _append(run_dir / HISTORY_FILE, json.dumps(line, separators=(",", ":")).encode("utf-8") + b"\n")


def remove_history(run_dir: Path) -> None:
    (run_dir / HISTORY_FILE).unlink(missing_ok=True)


def read_history(run_dir: Path, lines: int) -> list[dict[str, Any]]:
    """The first ``lines`` lines of history.jsonl; the file is cut back to them (a generation cut
    short after its line was appended). :class:`RunFolderError` when fewer are there."""
    path = run_dir / HISTORY_FILE
    if lines == 0:
        path.unlink(missing_ok=True)
        return []
    if not path.is_file():
        raise RunFolderError(f"{path}: missing, but the checkpoint covers {lines} lines of it; the folder "
                             "is damaged and cannot resume")
    out, size = [], 0
    with path.open("rb") as f:
        for raw in f:
            if len(out) == lines:
                break
            if not raw.endswith(b"\n"):
                break
            out.append(json.loads(raw))
            size += len(raw)
    if len(out) < lines:
        raise RunFolderError(f"{path}: {len(out)} complete lines, the checkpoint covers {lines}; the folder "
                             "is damaged and cannot resume")
    if path.stat().st_size != size:
        with path.open("r+b") as f:
            f.truncate(size)
            os.fsync(f.fileno())
    return out


# candidates.jsonl: the policy spec of every episode, so any can be re-flown. The episodes table
# holds each episode's seed, and the scenario is scenario.toml; what makes an episode reproducible
# besides them is its candidate's policy spec (JSON data, never a pickle). The campaign appends one
# line per episode, {"episode", "generation", "seed", "policy"}, with one write and an fsync per
# generation, so the file grows with the run (no rewrite of the history). A write cut short leaves
# at most a torn last line, which readers skip; on --resume the lines of the generations flown
# again are dropped first (truncate_candidates).


def append_candidates(run_dir: str | Path, generation: int, entries: Iterable[tuple[int, int, dict[str, Any]]]) -> None:
    """Append one generation's candidates, ``(episode index, episode seed, policy spec)`` each."""
    lines = "".join(json.dumps({"episode": int(i), "generation": int(generation), "seed": int(s), "policy": spec},
                               separators=(",", ":")) + "\n" for i, s, spec in entries)
    _append(Path(run_dir) / CANDIDATES_FILE, lines.encode("utf-8"))


def read_candidates(run_dir: str | Path) -> dict[int, dict[str, Any]]:
    """The recorded candidates by episode index (empty when the run folder has no such file)."""
    path = Path(run_dir) / CANDIDATES_FILE
    if not path.is_file():
        return {}
    out: dict[int, dict[str, Any]] = {}
    for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
        try:
            entry = json.loads(line)
            out[int(entry["episode"])] = entry
        except (json.JSONDecodeError, KeyError, TypeError, ValueError):
            continue  # a torn last line of an interrupted write
    return out


def truncate_candidates(run_dir: str | Path, generation: int) -> None:
    """Keep only the candidates of generations before ``generation`` (those a resume keeps)."""
    path = Path(run_dir) / CANDIDATES_FILE
    if not path.is_file():
        return
    kept = [e for e in read_candidates(run_dir).values() if int(e.get("generation", -1)) < generation]
    atomic_write_text(path, "".join(json.dumps(e, separators=(",", ":")) + "\n"
                                    for e in sorted(kept, key=lambda e: e["episode"])))


def find_candidate(run_dir: str | Path, episode: int) -> dict[str, Any] | None:
    """The seed and policy spec of one episode, from ``candidates.jsonl`` or else ``best.json``.

    Returns ``{"episode", "seed", "policy", ...}``, or None when the run folder does not hold that
    episode's policy (a folder written before ``candidates.jsonl`` keeps only the best candidates).
    """
    found = read_candidates(run_dir).get(int(episode))
    if found is not None:
        return found
    best = Path(run_dir) / BEST_FILE
    if best.is_file():
        try:
            entries = json.loads(best.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError):
            return None
        for entry in entries if isinstance(entries, list) else []:
            if isinstance(entry, dict) and entry.get("episode") == int(episode) and "policy" in entry:
                return entry
    return None
