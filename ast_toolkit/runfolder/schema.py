"""The run folder's schema: its file names, table columns, run.json keys and layout version."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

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
#: episodes.csv: the behaviour descriptors (``ast_toolkit.measures.behaviour.DESCRIPTORS``), empty when invalid.
DESCRIPTOR_COLUMNS = ("t_max_d", "f_u", "sink", "gap")
#: episodes.csv: the facts the mechanism rules read at a trip (:mod:`ast_toolkit.measures.facts`),
#: empty when the monitor did not trip.
FACT_COLUMNS = ("trip_d_deg", "trip_integrator_gap_deg", "trip_median_du_dps", "trip_modes_differ",
                "trip_wow_changed")
#: episodes.csv: a trip's root-cause attribution (:mod:`ast_toolkit.measures.attribution`): the
#: mechanism's name, the top factor's key and the one-line text of the top causes; empty when the
#: monitor did not trip.
ATTRIBUTION_COLUMNS = ("mechanism", "cause", "causes")
#: The columns of episodes.csv, in order. Written here, not derived from the simulator's names,
#: so that a change to them is a change to the schema (tests/test_runfolder.py checks they agree).
EPISODE_COLUMNS = (
    ("episode", "generation", "seed", "fitness", "valid", "error", "return", "max_d_deg", "sustained_d_deg",
     "max_d_time_s", "duration_s", "end_reason", "touchdown_sink_fps", "bounces")
    + ORACLE_COLUMNS
    + DESCRIPTOR_COLUMNS
    + ("trace", "invalid_reason", "invalid_frame")
    + FACT_COLUMNS  # the facts the mechanism rules read at a trip
    + ATTRIBUTION_COLUMNS  # the trip's root cause: mechanism, cause, causes
)
#: The columns of generations.csv, in order.
GENERATION_COLUMNS = ("generation", "episodes", "sim_seconds", "best_fitness", "mean_fitness", "failures",
                      "trips", "metrics")
#: The keys of run.json, in the order written (``stop_reason`` only in a stopped campaign's).
RUN_JSON_KEYS = ("schema_version", "status", "agent", "policy", "policy_dim", "seed", "objective", "budget",
                 "scenario", "run_dir", "versions", "lanes", "generations", "episodes", "sim_seconds", "trips",
                 "failures", "best_fitness", "best_max_d_deg", "first_trip", "settings_sha256", "timing", "stop_reason")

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
