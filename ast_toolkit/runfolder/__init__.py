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
its layout is version 1. One of a newer (or unknown) version is refused with one line. This package
reads and writes files only: it imports neither the simulator, JSBSim, nor the campaign.

Its modules: :mod:`~ast_toolkit.runfolder.schema` (names, columns, version),
:mod:`~ast_toolkit.runfolder.tables` (the tables and their typed rows), :mod:`~ast_toolkit.runfolder.files`
(the JSON files), :mod:`~ast_toolkit.runfolder.logs` (the append-only logs) and
:mod:`~ast_toolkit.runfolder.folder` (the folder as a whole). Everything public is here too.
"""

from ast_toolkit.runfolder.files import (  # noqa: F401
    check_run_json,
    mark_failed,
    read_checkpoint,
    read_run_json,
    read_settings,
    read_timing,
    settings_hash,
    write_best,
    write_checkpoint,
    write_run_json,
    write_scenario,
    write_settings,
    write_timing,
)
from ast_toolkit.runfolder.folder import (  # noqa: F401
    FolderLock,
    check_candidates,
    check_no_links,
    check_traces,
    holds_run,
    remove_leftovers,
    remove_results,
    remove_run,
)
from ast_toolkit.runfolder.logs import (  # noqa: F401
    append_candidates,
    append_history,
    find_candidate,
    read_candidates,
    read_history,
    remove_history,
    truncate_candidates,
)
from ast_toolkit.runfolder.schema import (  # noqa: F401
    ATTRIBUTION_COLUMNS,
    BEST_FILE,
    CANDIDATES_FILE,
    CHECKPOINT_FILE,
    DESCRIPTOR_COLUMNS,
    EPISODE_COLUMNS,
    EPISODE_REQUIRED,
    EPISODES_FILE,
    FACT_COLUMNS,
    GENERATION_COLUMNS,
    GENERATION_REQUIRED,
    GENERATIONS_FILE,
    HISTORY_FILE,
    ORACLE_COLUMNS,
    RUN_FILE,
    RUN_FILES,
    RUN_JSON_KEYS,
    SCENARIO_FILE,
    SCHEMA_VERSION,
    SETTINGS_FILE,
    TIMING_FILE,
    TRACES_DIR,
    RunFolderError,
    check_run_dir_version,
    check_schema_version,
    trace_path,
)
from ast_toolkit.runfolder.tables import (  # noqa: F401
    EpisodeRow,
    check_cells,
    csv_text,
    fmt,
    read_csv,
    read_episodes,
    read_generations,
    read_table,
    write_tables,
)
