"""The run folder's JSON files and its scenario: run.json, settings.json, best.json, timing.json,
checkpoint.json and scenario.toml, each written atomically and read back checked."""

from __future__ import annotations

import hashlib
import json
import math
import re
from pathlib import Path
from typing import Any

from ast_toolkit.fileio import atomic_write_text
from ast_toolkit.runfolder.schema import (
    _INT,
    _NUM,
    _STR,
    BEST_FILE,
    CHECKPOINT_FILE,
    RUN_FILE,
    RUN_FILES,
    RUN_JSON_KEYS,
    RUN_JSON_SPEC,
    SCENARIO_FILE,
    SCHEMA_VERSION,
    SETTINGS_FILE,
    TIMING_FILE,
    RunFolderError,
    check_schema_version,
)
from ast_toolkit.scenario import SLUG_PATTERN, SLUG_TEXT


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
