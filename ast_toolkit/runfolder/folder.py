"""The run folder as a whole: whether it holds a run, what a restart deletes, the checks a
reader or a resumed campaign makes before it trusts the folder, and the lock a campaign holds while
it writes it."""

from __future__ import annotations

import fcntl
import os
from pathlib import Path

from ast_toolkit.runfolder.logs import read_candidates
from ast_toolkit.runfolder.schema import (
    BEST_FILE,
    CANDIDATES_FILE,
    CHECKPOINT_FILE,
    EPISODES_FILE,
    GENERATIONS_FILE,
    HISTORY_FILE,
    RUN_FILE,
    SCENARIO_FILE,
    SETTINGS_FILE,
    TIMING_FILE,
    TRACES_DIR,
    RunFolderError,
)


class FolderLock:
    """An exclusive lock on a run folder: one campaign writes a folder at a time.

    It is ``flock`` on the folder itself (no file is added to it): held from the campaign's start or
    resume to its end, released by :meth:`release`, or by the system when the process dies (a killed
    campaign never leaves a stale lock). Readers (``report``, ``trace``, ``compare``) take none.

    Raises:
        RunFolderError: another campaign, in this or another process, holds the folder.
    """

    def __init__(self, run_dir: Path):
        self.fd: int | None = os.open(run_dir, os.O_RDONLY)
        try:
            fcntl.flock(self.fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(self.fd)
            self.fd = None
            raise RunFolderError(f"{run_dir}: another campaign is writing this run folder (a process is running or "
                                 "resuming it); wait for it to end, or stop it, then resume") from None

    def release(self) -> None:
        """Release the lock (again: nothing)."""
        if self.fd is not None:
            fd, self.fd = self.fd, None
            os.close(fd)  # closing the descriptor releases its flock

    def __del__(self) -> None:
        self.release()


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
    if traces.is_dir() and not traces.is_symlink():
        for trace in traces.glob("episode-*.mcap"):  # the traces of the generation it did not finish
            trace.unlink()
        if not any(traces.iterdir()):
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
