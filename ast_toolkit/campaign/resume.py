"""What ``--resume`` may change, and the checks that a run folder's scenario is the one it started with."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ast_toolkit.runfolder import (
    SCENARIO_FILE,
    RunFolderError,
    check_run_dir_version,
    read_settings,
    settings_hash,
)
from ast_toolkit.scenario import Scenario, ScenarioError, load_scenario, scenario_from_dict

#: The scenario keys ``--resume`` may change: the budget and where the rollouts fly, never the search.
RESUMABLE_KEYS = ("campaign.episodes", "campaign.sim_seconds", "campaign.workers", "campaign.backend",
                  "campaign.address")


def _flatten(data: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in data.items():
        if isinstance(value, dict) and value:
            out.update(_flatten(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def campaign_settings(scenario: Scenario) -> dict[str, Any]:
    """The scenario as dotted keys, less :data:`RESUMABLE_KEYS`: what a resumed run must share."""
    return {k: v for k, v in _flatten(scenario.to_dict()).items() if k not in RESUMABLE_KEYS}


def _default_settings() -> dict[str, Any]:
    """The settings of a scenario that sets nothing (every key at its default)."""
    return campaign_settings(scenario_from_dict({"name": "defaults"}))


def check_settings(run_dir: Path, scenario: Scenario) -> None:
    """Refuse a scenario.toml that is not the one the run started with (RESUMABLE_KEYS aside). A key
    that the settings do not hold (the run was started by a version without it) is no difference
    while it holds its default."""
    sha, before = read_settings(run_dir)
    now = campaign_settings(scenario)
    if settings_hash(now) != sha:
        # A key the run's version did not have, at its default, is the behaviour that version had.
        defaults = _default_settings()
        now = {k: v for k, v in now.items() if k in before or k not in defaults or v != defaults[k]}
    if settings_hash(now) != sha:
        differ = sorted(k for k in before.keys() | now.keys() if before.get(k, None) != now.get(k, None)
                        or (k in before) != (k in now))
        shown = ", ".join(f"{k} ({before.get(k, 'unset')!r} -> {now.get(k, 'unset')!r})" for k in differ[:5])
        more = f" and {len(differ) - 5} more" if len(differ) > 5 else ""
        raise RunFolderError(f"{run_dir / SCENARIO_FILE}: differs from the settings the run started with: "
                             f"{shown}{more}; only {', '.join(RESUMABLE_KEYS)} may change on --resume")


def resumed_scenario(run_dir: Path, updates: dict[str, Any] | None) -> Scenario:
    """The scenario of ``run_dir`` with ``updates`` (resumable keys only), checked against its settings.

    Raises:
        RunFolderError: not a run folder, one of a newer version, a key that may not change, or a
            scenario.toml that differs from the settings the run started with.
    """
    if not (run_dir / SCENARIO_FILE).is_file():
        raise RunFolderError(f"{run_dir}: not a run folder (no {SCENARIO_FILE})")
    check_run_dir_version(run_dir)
    try:
        scenario = load_scenario(run_dir / SCENARIO_FILE)
    except ScenarioError as err:
        raise RunFolderError(str(err)) from None
    for key in updates or {}:
        if key not in RESUMABLE_KEYS:
            raise RunFolderError(f"--resume: {key} cannot change in a running campaign (only the budget, "
                                 "the workers and the backend can)")
    check_settings(run_dir, scenario)
    return scenario.with_updates(updates) if updates else scenario
