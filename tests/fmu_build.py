"""The example pitch-law FMUs for tests: examples/fmu_pitch_law/build.py's build(), loaded by path
(the example is a script, not a module of the package), and small edits of built FMUs."""

from __future__ import annotations

import importlib.util
import re
import sys
import zipfile
from collections.abc import Callable, Iterable
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parents[1]
BUILD_SCRIPT = ROOT / "examples" / "fmu_pitch_law" / "build.py"


def build_module() -> ModuleType:
    """examples/fmu_pitch_law/build.py as a module."""
    spec = importlib.util.spec_from_file_location("fmu_pitch_law_build", BUILD_SCRIPT)
    assert spec is not None and spec.loader is not None
    module = sys.modules.get(spec.name)
    if module is None:
        module = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = module  # its dataclasses resolve their annotations through it
        spec.loader.exec_module(module)
    return module


def build_fmus(out_dir: Path, variants: Iterable[str]) -> dict[str, Path]:
    """Build ``variants`` (build.py's names) into ``out_dir``: variant -> FMU path."""
    return build_module().build(out_dir, variants=tuple(variants))


def edit_fmu(source: Path, target: Path, *, xml: Callable[[str], str] = lambda text: text,
             rename: Callable[[str], str] = lambda name: name) -> Path:
    """A copy of the FMU ``source`` at ``target`` with its modelDescription.xml passed through ``xml``
    and its member names through ``rename``."""
    with zipfile.ZipFile(source) as zin, zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            data = zin.read(info.filename)
            if info.filename == "modelDescription.xml":
                data = xml(data.decode("utf-8")).encode("utf-8")
            zout.writestr(rename(info.filename), data)
    return target


def sub_once(pattern: str, replacement: str) -> Callable[[str], str]:
    """An ``xml`` edit for :func:`edit_fmu`: replace the one match of ``pattern`` (it must match once)."""

    def edit(text: str) -> str:
        new, n = re.subn(pattern, replacement, text)
        assert n == 1, f"{pattern!r} matches {n} times"
        return new

    return edit
