"""The run folder: its files, their schemas (with a version), and the functions that read and write them.

A campaign (:mod:`ast_toolkit.campaign`) writes one run folder; ``compare``, the report and
``ast-toolkit trace`` read it, all through this module. Every file is written atomically (an
interruption at any moment leaves the folder consistent), except the two append-only logs, which
are appended and fsynced once per generation (a torn last line is what an interruption can leave)::

    scenario.toml      the resolved scenario, command-line overrides included
    settings.json      the settings resume must not change (the scenario less the resumable keys),
                       with their SHA-256; ``--resume`` refuses a scenario.toml that differs from them
    run.json           what ran (attacker, parameterisation, seed, versions) and its status: running,
                       finished, stopped (mostly invalid episodes) or failed (an error; its
                       stop_reason says which), with the keys RUN_JSON_KEYS and the SCHEMA_VERSION
    episodes.csv       one row per episode (EPISODE_COLUMNS, then three columns per requirement of the
                       scenario: req_<name>_rho, req_<name>_s, req_<name>_by; none without requirements)
    generations.csv    one row per generation (GENERATION_COLUMNS)
    best.json          the best candidates so far (parameters, policy spec, fitness), and each
                       candidate group's best (LEADS: one per skill)
    checkpoint.json    the attacker's state and the campaign's counters after the last generation
                       (written at the start too), without the attacker's append-only history
    history.jsonl      that history: one line per generation, appended and fsynced; the checkpoint
                       says how many lines it covers, resume cuts the file back to them
    candidates.jsonl   the policy spec of every episode, one line each, appended once a generation
    timing.json        wall-clock seconds of the generations, and of the trace writing among them
    traces/            saved episodes (``traces/episode-NNNNNNN.mcap``)

A run folder without ``schema_version`` in run.json was written before the version was recorded;
its layout is version 1. One of a newer (or unknown) version is refused with one line. This module
reads files only: it imports neither the simulator, JSBSim, nor the campaign.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import os
import re
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from ast_toolkit.fileio import atomic_write_text
from ast_toolkit.mechanism_facts import ATTRIBUTION_COLUMNS, FACT_COLUMNS
from ast_toolkit.scenario import SLUG_PATTERN, SLUG_TEXT

#: The run folder's layout version, written into run.json; readers refuse a newer one.
SCHEMA_VERSION = 1

SCENARIO_FILE = "scenario.toml"
SETTINGS_FILE = "settings.json"
RUN_FILE = "run.json"
EPISODES_FILE = "episodes.csv"
GENERATIONS_FILE = "generations.csv"
BEST_FILE = "best.json"
CHECKPOINT_FILE = "checkpoint.json"
HISTORY_FILE = "history.jsonl"
CANDIDATES_FILE = "candidates.jsonl"
TIMING_FILE = "timing.json"
TRACES_DIR = "traces"

#: episodes.csv: the time of each oracle's first firing (``<oracle>_s``, the oracles of
#: ``ast_toolkit.contract.ORACLES``, in their order), empty when it did not fire.
ORACLE_COLUMNS = ("monitor_trip_s", "hard_landing_s", "tail_strike_s", "bounce_s", "loss_of_control_s", "sim_fault_s")
#: episodes.csv: the behaviour descriptors (``ast_toolkit.behaviour.DESCRIPTORS``), empty when invalid.
DESCRIPTOR_COLUMNS = ("t_max_d", "f_u", "sink", "gap")
#: The columns of episodes.csv, in order. Written here, not derived from the simulator's names,
#: so that a change to them is a change to the schema (tests/test_runfolder.py checks they agree).
EPISODE_COLUMNS = (
    ("episode", "generation", "seed", "fitness", "valid", "error", "return", "max_d_deg", "sustained_d_deg",
     "max_d_time_s", "duration_s", "end_reason", "touchdown_sink_fps", "bounces")
    + ORACLE_COLUMNS
    + DESCRIPTOR_COLUMNS
    + ("trace", "invalid_reason", "invalid_frame")
    + FACT_COLUMNS  # the facts the mechanism rules read at a trip (ast_toolkit.mechanism_facts)
    + ATTRIBUTION_COLUMNS  # the trip's root cause (ast_toolkit.attribution): mechanism, cause, causes
)
#: The columns of generations.csv, in order.
GENERATION_COLUMNS = ("generation", "episodes", "sim_seconds", "best_fitness", "mean_fitness", "failures",
                      "trips", "metrics")
#: The keys of run.json, in the order written (``stop_reason`` only in a stopped campaign's).
RUN_JSON_KEYS = ("schema_version", "status", "agent", "policy", "policy_dim", "seed", "objective", "budget",
                 "scenario", "run_dir", "versions", "generations", "episodes", "sim_seconds", "trips", "failures",
                 "best_fitness", "best_max_d_deg", "first_trip", "settings_sha256", "timing", "stop_reason")

#: The columns every reader of episodes.csv and generations.csv needs (older folders lack later ones).
EPISODE_REQUIRED = ("episode", "generation", "seed", "valid", "fitness", "max_d_deg", "duration_s", "trace")
GENERATION_REQUIRED = ("generation", "episodes", "best_fitness")
#: The files without which a folder is not a run folder (for the readers).
RUN_FILES = (RUN_FILE, SCENARIO_FILE, EPISODES_FILE, GENERATIONS_FILE)

_INT, _NUM, _STR = "an integer", "a number", "a string"
#: run.json keys the readers need, and what each must be (nested dicts by their own spec).
RUN_JSON_SPEC: dict[str, Any] = {
    "agent": _STR, "policy": _STR, "seed": _INT, "episodes": _INT, "sim_seconds": _NUM,
    "budget": {"episodes": _INT, "sim_seconds": _NUM},
    "versions": {"ast_toolkit": _STR, "jsbsim": _STR},
}


class RunFolderError(ValueError):
    """A run folder, or one of its files, that cannot be read (missing, corrupt, or of a newer version)."""


# -- paths --------------------------------------------------------------------------------------


def trace_path(index: int) -> str:
    """The trace of episode ``index``, relative to the run folder."""
    return f"{TRACES_DIR}/episode-{index:07d}.mcap"


def holds_run(run_dir: Path) -> bool:
    """Whether ``run_dir`` holds a run already (a checkpoint or a run.json)."""
    return (run_dir / CHECKPOINT_FILE).exists() or (run_dir / RUN_FILE).exists()


def remove_leftovers(run_dir: Path) -> None:
    """Delete the temporary files of interrupted atomic writes (``.NAME.XXXXXXXX.tmp``)."""
    for leftover in [*run_dir.glob(".*.tmp"), *(run_dir / TRACES_DIR).glob(".*.tmp")]:
        leftover.unlink(missing_ok=True)


def remove_results(run_dir: Path) -> None:
    """Delete the result tables and the history (a run stopped before its first checkpoint starts again)."""
    for name in (EPISODES_FILE, GENERATIONS_FILE, BEST_FILE, HISTORY_FILE):
        (run_dir / name).unlink(missing_ok=True)


def remove_run(run_dir: Path) -> None:
    """Delete every file a campaign writes (a run that failed before its first generation, taken over
    by a new one); files of other names stay."""
    remove_leftovers(run_dir)
    for name in (SCENARIO_FILE, SETTINGS_FILE, RUN_FILE, CHECKPOINT_FILE, CANDIDATES_FILE, TIMING_FILE):
        (run_dir / name).unlink(missing_ok=True)
    remove_results(run_dir)
    traces = run_dir / TRACES_DIR
    if traces.is_dir() and not traces.is_symlink() and not any(traces.iterdir()):
        traces.rmdir()


def check_no_links(run_dir: Path) -> None:
    """Refuse a run folder with a symbolic link among its entries or its traces: everything a reader
    opens and a resumed campaign writes stays inside the folder. The folder itself may be a link.

    Raises:
        RunFolderError: naming the first link found.
    """
    run_dir = Path(run_dir)
    for folder in (run_dir, run_dir / TRACES_DIR):
        if not folder.is_dir():
            continue
        for entry in sorted(folder.iterdir()):
            if entry.is_symlink():
                raise RunFolderError(f"{entry}: a symbolic link (to {os.readlink(entry)}); the files of a run folder "
                                     "must be its own, so that nothing is read or written outside it")


# -- the version --------------------------------------------------------------------------------


def check_schema_version(info: dict[str, Any], where: Path) -> None:
    """Refuse a run.json of a newer (or unknown) run-folder version; none recorded is version 1."""
    version = info.get("schema_version", 1)
    if isinstance(version, bool) or not isinstance(version, int) or not 1 <= version <= SCHEMA_VERSION:
        raise RunFolderError(f"{where}: run folder schema version {json.dumps(version)[:20]}, this ast_toolkit reads "
                             f"version {SCHEMA_VERSION}: written by a newer or unknown version of ast_toolkit")


def check_run_dir_version(run_dir: Path) -> None:
    """:func:`check_schema_version` on ``run_dir``'s run.json, when it is there and is a JSON object."""
    try:
        info = json.loads((run_dir / RUN_FILE).read_text())
    except (OSError, json.JSONDecodeError, UnicodeDecodeError):
        return  # missing or torn: rewritten by the campaign
    if isinstance(info, dict):
        check_schema_version(info, run_dir / RUN_FILE)


# -- tables -------------------------------------------------------------------------------------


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


def read_episodes(run_dir: Path) -> tuple[list[dict[str, str]], list[str]]:
    """episodes.csv's rows and column names (:func:`read_table`)."""
    return read_table(Path(run_dir) / EPISODES_FILE, EPISODE_REQUIRED)


def read_generations(run_dir: Path) -> list[dict[str, str]]:
    """generations.csv's rows (:func:`read_table`)."""
    return read_table(Path(run_dir) / GENERATIONS_FILE, GENERATION_REQUIRED)[0]


def write_tables(run_dir: Path, episodes: list[dict[str, str]], generations: list[dict[str, str]],
                 episode_columns: tuple[str, ...] = EPISODE_COLUMNS) -> None:
    """episodes.csv (``episode_columns``: EPISODE_COLUMNS and the scenario's requirement columns)
    and generations.csv."""
    atomic_write_text(run_dir / EPISODES_FILE, csv_text(episode_columns, episodes))
    atomic_write_text(run_dir / GENERATIONS_FILE, csv_text(GENERATION_COLUMNS, generations))


# -- run.json -----------------------------------------------------------------------------------


def write_run_json(run_dir: Path, info: dict[str, Any]) -> None:
    """run.json: ``info`` (RUN_JSON_KEYS less schema_version), the schema version first."""
    unknown = set(info) - set(RUN_JSON_KEYS)
    if unknown:
        raise ValueError(f"run.json keys not in RUN_JSON_KEYS: {', '.join(sorted(unknown))}")
    atomic_write_text(run_dir / RUN_FILE, json.dumps({"schema_version": SCHEMA_VERSION, **info}, indent=2) + "\n")


def mark_failed(run_dir: Path, reason: str) -> None:
    """Set run.json's status to ``failed`` with ``reason`` as its stop_reason, keeping its counts
    (those of the last completed generation, as the tables' and the checkpoint's)."""
    info = json.loads((run_dir / RUN_FILE).read_text())
    info.update(status="failed", stop_reason=reason)
    atomic_write_text(run_dir / RUN_FILE, json.dumps(info, indent=2) + "\n")


def check_run_json(info: Any, where: Path) -> None:
    """Refuse a run.json of a newer version, without a key the readers need, or with a value of the wrong type."""

    def check(obj: Any, spec: dict[str, Any], prefix: str) -> None:
        if not isinstance(obj, dict):
            raise RunFolderError(f"{where}: {prefix.rstrip('.') or 'the file'} is not a JSON object")
        for key, want in spec.items():
            name = prefix + key
            if key not in obj:
                raise RunFolderError(f"{where}: key {name!r} missing (a run.json written by `ast-toolkit run` has it)")
            value = obj[key]
            if isinstance(want, dict):
                check(value, want, name + ".")
                continue
            ok = {_INT: isinstance(value, int) and not isinstance(value, bool),
                  _NUM: isinstance(value, (int, float)) and not isinstance(value, bool)
                  and math.isfinite(value),
                  _STR: isinstance(value, str)}[want]
            if not ok:
                raise RunFolderError(f"{where}: {name} is {json.dumps(value)[:60]}, expected {want}")

    if isinstance(info, dict):
        check_schema_version(info, where)
    check(info, RUN_JSON_SPEC, "")
    # Names that become parts of paths (the report's folder reports/<scenario>-<agent>): slugs only.
    for key in ("agent", "scenario"):
        name = info.get(key)
        if name is not None and not (isinstance(name, str) and len(name) <= 50 and re.fullmatch(SLUG_PATTERN, name)):
            raise RunFolderError(f"{where}: {key} is {json.dumps(name)[:60]}, expected {SLUG_TEXT}, 1 to 50 "
                                 "characters")
    ft = info.get("first_trip")
    if ft is not None and not isinstance(ft, dict):
        raise RunFolderError(f"{where}: first_trip is {json.dumps(ft)[:60]}, expected an object or null")
    if info.get("run_dir") is not None and not isinstance(info["run_dir"], str):
        raise RunFolderError(f"{where}: run_dir is {json.dumps(info['run_dir'])[:60]}, expected a string")


def read_run_json(run_dir: Path) -> dict[str, Any]:
    """run.json, checked (:func:`check_run_json`); :class:`RunFolderError` when missing or corrupt."""
    path = Path(run_dir) / RUN_FILE
    try:
        info = json.loads(path.read_text())
    except FileNotFoundError:
        raise RunFolderError(f"{path}: missing (a run folder holds {', '.join(RUN_FILES)})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise RunFolderError(f"{path}: corrupt ({err})") from None
    check_run_json(info, path)
    return info


# -- settings, best, timing, checkpoint ---------------------------------------------------------


def settings_hash(settings: dict[str, Any]) -> str:
    """SHA-256 (hex) of a campaign's settings as canonical JSON."""
    text = json.dumps(settings, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def write_settings(run_dir: Path, settings: dict[str, Any]) -> None:
    """settings.json: the settings with their :func:`settings_hash`."""
    data = {"sha256": settings_hash(settings), "settings": settings}
    atomic_write_text(run_dir / SETTINGS_FILE, json.dumps(data, indent=1, sort_keys=True) + "\n")


def read_settings(run_dir: Path) -> tuple[str, dict[str, Any]]:
    """settings.json's (sha256, settings), checked against each other; :class:`RunFolderError` otherwise."""
    path = run_dir / SETTINGS_FILE
    try:
        stored = json.loads(path.read_text())
        sha, settings = stored["sha256"], stored["settings"]
        if not isinstance(settings, dict) or settings_hash(settings) != sha:
            raise ValueError("its settings do not match their sha256")
    except FileNotFoundError:
        raise RunFolderError(f"{path}: missing; without it the run's settings cannot be checked, so it "
                             "cannot resume (start the run again in another --out)") from None
    except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError, ValueError) as err:
        raise RunFolderError(f"{path}: damaged ({err}); the run cannot resume") from None
    return sha, settings


def write_scenario(run_dir: Path, toml_text: str) -> None:
    atomic_write_text(run_dir / SCENARIO_FILE, toml_text)


def write_best(run_dir: Path, best: list[dict[str, Any]]) -> None:
    atomic_write_text(run_dir / BEST_FILE, json.dumps(best, indent=1) + "\n")


def write_timing(run_dir: Path, wall_s: float, trace_s: float) -> None:
    """timing.json (wall-clock figures differ from run to run: kept apart from the results)."""
    atomic_write_text(run_dir / TIMING_FILE, json.dumps({"wall_s": wall_s, "trace_s": trace_s}) + "\n")


def read_timing(run_dir: Path) -> tuple[float, float] | None:
    """timing.json's (wall_s, trace_s), None when there is none or it cannot be read: it holds
    wall-clock figures only, so a damaged one never stops a resume (the count starts again)."""
    path = run_dir / TIMING_FILE
    try:
        t = json.loads(path.read_text())
        wall_s, trace_s = float(t["wall_s"]), float(t["trace_s"])
    except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError):
        return None
    return (wall_s, trace_s) if math.isfinite(wall_s) and math.isfinite(trace_s) else None


def write_checkpoint(run_dir: Path, ckpt: dict[str, Any]) -> None:
    atomic_write_text(run_dir / CHECKPOINT_FILE, json.dumps(ckpt) + "\n")


def read_checkpoint(run_dir: Path) -> dict[str, Any] | None:
    """checkpoint.json as a JSON object, None when there is none; :class:`RunFolderError` when corrupt."""
    path = run_dir / CHECKPOINT_FILE
    if not path.is_file():
        return None
    try:
        ckpt = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise RunFolderError(f"{path}: corrupt checkpoint ({err}); start the run again") from None
    if not isinstance(ckpt, dict):
        raise RunFolderError(f"{path}: corrupt checkpoint (not a JSON object); start the run again")
    return ckpt


# -- the append-only logs -----------------------------------------------------------------------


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


def check_candidates(run_dir: str | Path, episodes: int) -> None:
    """Refuse a candidates.jsonl that lacks the policy of one of the first ``episodes`` episodes
    (missing, garbled or cut short): a resumed run must keep every episode re-flyable.

    Raises:
        RunFolderError: naming the file and the first episode without its policy.
    """
    path = Path(run_dir) / CANDIDATES_FILE
    if episodes == 0:
        return
    if not path.is_file():
        raise RunFolderError(f"{path}: missing, but the checkpoint covers {episodes} episodes; without their "
                             "policies they cannot be re-flown, so the folder cannot resume (start the run again "
                             "in another --out)")
    found = read_candidates(run_dir)
    missing = [i for i in range(episodes) if i not in found]
    if missing:
        raise RunFolderError(f"{path}: holds the policies of {episodes - len(missing)} of the {episodes} episodes "
                             f"the checkpoint covers (first missing: episode {missing[0]}); the folder is damaged "
                             "and cannot resume")


def check_traces(run_dir: str | Path, rows: list[dict[str, str]]) -> None:
    """Refuse rows whose ``trace`` is not a file inside the run folder.

    Raises:
        RunFolderError: naming the first missing trace and how many are missing.
    """
    run_dir = Path(run_dir)
    named = [r["trace"] for r in rows if r.get("trace")]
    outside = [t for t in named if Path(t).is_absolute() or ".." in Path(t).parts]
    if outside:
        raise RunFolderError(f"{run_dir / EPISODES_FILE}: trace {outside[0]!r} is not a path inside the run folder")
    missing = [t for t in named if not (run_dir / t).is_file()]
    if missing:
        more = f" (and {len(missing) - 1} more of the {len(named)} traces episodes.csv names)" if len(missing) > 1 else ""
        raise RunFolderError(f"{run_dir / missing[0]}: missing{more}; the folder is damaged and cannot resume")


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
