"""What an FMU lane keeps once per process: the extraction folder of each FMU, and the FMI logger
callbacks that keep each lane's last error message (:mod:`ast_toolkit.lanes.fmu` reads them).

An FMU is extracted once per process and SHA-256 digest, into a cache folder under the system's
temporary folder that is removed when the process exits.
"""

from __future__ import annotations

import atexit
import ctypes
import io
import itertools
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import fmpy
from fmpy.fmi2 import defaultCallbacks as _fmpy_fmi2_callbacks
from fmpy.fmi2 import fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

from ast_toolkit.lanes.fmu_model import FmuSpec

__all__ = ["FMI_WARNING", "extract", "fmi2_callbacks", "fmi3_logger", "messages"]

#: FMI status values above this one are errors (their message is kept).
FMI_WARNING = 1

# -- extraction ---------------------------------------------------------------------------------------

_cache_root: Path | None = None
_cache_pid = -1
_extracted: dict[tuple[str, int], Path] = {}
_instance_slots = itertools.count(1)


def cache_folder() -> Path:
    """This process's extraction folder (a forked child makes its own)."""
    global _cache_root, _cache_pid
    if _cache_root is None or _cache_pid != os.getpid():
        _cache_root = Path(tempfile.mkdtemp(prefix="ast_toolkit_fmu."))
        _cache_pid = os.getpid()
        _extracted.clear()
        atexit.register(shutil.rmtree, _cache_root, ignore_errors=True)
    return _cache_root


def extract(spec: FmuSpec) -> Path:
    """The folder ``spec``'s FMU is extracted to: one per digest, or one per instance for an FMU that
    can be instantiated only once per process (each copy of its library is loaded apart)."""
    root = cache_folder()
    key = (spec.data_sha256, next(_instance_slots) if spec.once_per_process else 0)
    folder = _extracted.get(key)
    if folder is None:
        folder = root / f"{spec.data_sha256[:20]}-{key[1]}"
        tmp = Path(tempfile.mkdtemp(prefix=".extract.", dir=root))
        fmpy.extract(io.BytesIO(spec.data), unzipdir=tmp)
        os.replace(tmp, folder)
        _extracted[key] = folder
    return folder


# -- logging ----------------------------------------------------------------------------------
# fmpy formats an FMI 2.0 logger's variadic arguments in a native proxy that calls one Python logger for
# the whole process; each lane passes its own componentEnvironment, which routes the message back to it.

messages: dict[int, str] = {}


def fmi2_log(environment: int | None, instance_name: bytes, status: int, category: bytes, message: bytes) -> None:
    if status > FMI_WARNING and message:
        messages[environment or 0] = message.decode("utf-8", errors="replace")


_fmi2_logger = fmi2CallbackLoggerTYPE(fmi2_log)


def fmi3_logger(lane_id: int) -> Any:
    """An FMI 3.0 logMessage callback that keeps a lane's last error message."""

    def log(environment: Any, status: int, category: bytes, message: bytes) -> None:
        if status > FMI_WARNING and message:
            messages[lane_id] = message.decode("utf-8", errors="replace")

    return log


def fmi2_callbacks(environment: int) -> fmi2CallbackFunctions:
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = _fmi2_logger
    callbacks.allocateMemory = _fmpy_fmi2_callbacks.allocateMemory
    callbacks.freeMemory = _fmpy_fmi2_callbacks.freeMemory
    callbacks.componentEnvironment = environment
    from fmpy.logging import addLoggerProxy

    addLoggerProxy(ctypes.byref(callbacks))
    return callbacks
