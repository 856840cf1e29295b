"""Build the pitch-law FMUs: the toolkit's default pitch law in C, as FMI co-simulation FMUs.

Usage::

    python examples/fmu_pitch_law/build.py [--out DIR] [--variant NAME ...]

Each FMU is a source FMU with a compiled binary for Linux x86-64 (``binaries/linux64`` for FMI 2.0,
``binaries/x86_64-linux`` for FMI 3.0): its ``sources/`` folder holds the C files and the
configuration header that rebuild the same binary. The variants (``--variant``, all of the
default ones when none is named):

======================  ====================================  ===========================================
variant                 file                                  what
======================  ====================================  ===========================================
``fmi2``                ``pitch_law.fmu``                     the law, FMI 2.0
``fmi3``                ``pitch_law_fmi3.fmu``                the law, FMI 3.0
``stale_q``             ``pitch_law_stale_q.fmu``             defect: the law reads last frame's q sample
``debounce_gt``         ``pitch_law_debounce_gt.fmu``         defect: ground debounce counts ``>``, not ``>=``
``mode_prev_strut``     ``pitch_law_mode_prev_strut.fmu``     defect: the mode machine reads last frame's strut
``fault_after_N``       ``pitch_law_fault_after_N.fmu``       every doStep from frame N on returns an error
======================  ====================================  ===========================================

A defect or fault variant is FMI 2.0; prefix ``fmi3_`` (``fmi3_stale_q``) for its FMI 3.0 build. Every
variant has its own model identifier, model name and GUID (instantiation token); the GUID is derived
from the sources and the variant, so the same sources always build the same GUID.

The binary is compiled by the system C compiler (``$CC``, else ``cc``) in one call, with
``-ffp-contract=off`` and no fast-math flag, so that every floating-point operation is the Python
law's (fused multiply-adds would change the last bits). fmpy's ``build_platform_binary`` drives
CMake instead; the source FMUs this script writes rebuild with it too.

Importable: :func:`build` returns each variant's FMU path. Each file is written to a temporary
file beside it and renamed into place.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import uuid
import zipfile
from collections.abc import Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from xml.etree import ElementTree as ET

HERE = Path(__file__).resolve().parent
SRC = HERE / "src"
DEFAULT_OUT = HERE / "build"

#: The planted defects (the ``PITCH_DEFECT`` values of pitch_law.c).
DEFECTS = ("stale_q", "debounce_gt", "mode_prev_strut")
#: What ``build()`` and the command build when no variant is named.
DEFAULT_VARIANTS = ("fmi2", "fmi3", *DEFECTS)
#: The communication step the FMUs declare (DefaultExperiment stepSize), s: the toolkit's frame.
STEP_SIZE_S = "0.01"
#: The compiler flags: no fused multiply-add, no fast math (bit-for-bit equality with the Python law).
CFLAGS = ("-std=c99", "-O2", "-fPIC", "-shared", "-ffp-contract=off", "-fvisibility=hidden", "-Wall", "-Wextra")

_COMMON_SOURCES = ("pitch_vars.h", "pitch_law.h", "pitch_law.c", "pitch_model.h", "pitch_model.c")
_FMI_SOURCES = {
    "2.0": ("fmi2_wrapper.c", "fmi2/fmi2Functions.h", "fmi2/fmi2FunctionTypes.h", "fmi2/fmi2TypesPlatform.h"),
    "3.0": ("fmi3_wrapper.c", "fmi3/fmi3Functions.h", "fmi3/fmi3FunctionTypes.h", "fmi3/fmi3PlatformTypes.h"),
}
_PLATFORM = {"2.0": "linux64", "3.0": "x86_64-linux"}
_GENERATION_TOOL = "ast_toolkit examples/fmu_pitch_law/build.py"
_VARIANT = re.compile(r"^(?:(?P<fmi>fmi2|fmi3)(?:_|$))?(?P<kind>stale_q|debounce_gt|mode_prev_strut|fault_after_(?P<n>\d+))?$")
_ENTRY = re.compile(r'X\((REAL|INTEGER),\s*(\w+),\s*(\d+),\s*([-+.0-9eE]+),\s*"([^"]*)"\)')


class BuildError(RuntimeError):
    """The FMUs cannot be built here (no compiler, another platform, a compiler error)."""


@dataclass(frozen=True)
class Variant:
    """One FMU to build.

    Attributes:
        name: the variant's name (``fmi2``, ``fmi3``, ``stale_q``, ``fmi3_fault_after_100``, ...).
        fmi_version: ``2.0`` or ``3.0``.
        defect: the planted defect (one of :data:`DEFECTS`), or None.
        fault_after_frames: the frame from which every doStep fails, or None.
    """

    name: str
    fmi_version: str
    defect: str | None = None
    fault_after_frames: int | None = None

    @classmethod
    def parse(cls, name: str) -> Variant:
        """The variant called ``name``.

        Raises:
            ValueError: not a variant name (the message lists the forms allowed).
        """
        match = _VARIANT.match(name)
        if not name or match is None:
            raise ValueError(f"variant {name!r}: allowed are fmi2, fmi3, {', '.join(DEFECTS)}, fault_after_N "
                             "(N a frame number), each optionally prefixed fmi3_")
        fmi = "3.0" if match["fmi"] == "fmi3" else "2.0"
        kind = match["kind"]
        if kind is None:
            return cls("fmi3" if fmi == "3.0" else "fmi2", fmi)
        canonical = f"fmi3_{kind}" if fmi == "3.0" else kind
        if match["n"] is not None:
            return cls(canonical, fmi, fault_after_frames=int(match["n"]))
        return cls(canonical, fmi, defect=kind)

    @property
    def suffix(self) -> str:
        if self.defect is not None:
            return f"_{self.defect}"
        if self.fault_after_frames is not None:
            return f"_fault_after_{self.fault_after_frames}"
        return ""

    @property
    def model_identifier(self) -> str:
        """The FMU's model identifier, which is also its file name without ``.fmu``."""
        return "pitch_law" + ("_fmi3" if self.fmi_version == "3.0" else "") + self.suffix

    @property
    def model_name(self) -> str:
        return "pitch_law" + self.suffix


@dataclass(frozen=True)
class Variable:
    """One row of src/pitch_vars.h."""

    name: str
    value_reference: int
    type: str  # REAL or INTEGER
    causality: str  # parameter, input or output
    start: str
    description: str


def read_variables(header: Path = SRC / "pitch_vars.h") -> list[Variable]:
    """The FMU's variables, from the X-macro table of ``pitch_vars.h`` (the C code's own table)."""
    text = header.read_text()
    variables = []
    for causality, macro in (("parameter", "PITCH_PARAMETERS"), ("input", "PITCH_INPUTS"), ("output", "PITCH_OUTPUTS")):
        block = re.search(rf"#define {macro}\(X\)((?:[^\n]*\\\n)*[^\n]*)", text)
        if block is None:
            raise BuildError(f"{header}: no {macro} table")
        for kind, name, vr, start, description in _ENTRY.findall(block.group(1)):
            variables.append(Variable(name, int(vr), kind, causality, start, description))
    return variables


def _compiler() -> str:
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not cc:
        raise BuildError("no C compiler: install gcc (or set CC)")
    return cc


def _check_platform() -> None:
    if not sys.platform.startswith("linux") or platform.machine() not in ("x86_64", "AMD64"):
        raise BuildError(f"this script builds Linux x86-64 binaries; this is {sys.platform} {platform.machine()}")


def _sources(variant: Variant) -> list[Path]:
    return [SRC / name for name in (*_COMMON_SOURCES, *_FMI_SOURCES[variant.fmi_version])]


def _guid(variant: Variant, sources: Sequence[Path]) -> str:
    digest = hashlib.sha256()
    for path in sources:
        digest.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    digest.update(repr((variant, CFLAGS, STEP_SIZE_S)).encode())
    return "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, f"ast_toolkit:fmu_pitch_law:{digest.hexdigest()}")) + "}"


def _config_header(variant: Variant, guid: str) -> str:
    lines = [
        f"/* Build configuration of the FMU {variant.model_identifier} (written by build.py). */",
        "#ifndef PITCH_CONFIG_H",
        "#define PITCH_CONFIG_H",
        f'#define PITCH_GUID "{guid}"',
    ]
    if variant.defect is not None:
        lines.append(f"#define PITCH_DEFECT {variant.defect}")
    if variant.fault_after_frames is not None:
        lines.append(f"#define PITCH_FAULT_AFTER_FRAMES {variant.fault_after_frames}")
    return "\n".join([*lines, "#endif", ""])


def _description(variant: Variant) -> str:
    what = "The toolkit's default pitch law (ast_toolkit.lanes.pitch), one lane frame per step"
    if variant.defect is not None:
        what += f", with the planted defect {variant.defect}"
    if variant.fault_after_frames is not None:
        what += f", failing every step from frame {variant.fault_after_frames} on"
    return what


def _model_description(variant: Variant, guid: str, variables: Sequence[Variable], c_files: Iterable[str]) -> bytes:
    fmi3 = variant.fmi_version == "3.0"
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": variant.fmi_version,
        "modelName": variant.model_name,
        ("instantiationToken" if fmi3 else "guid"): guid,
        "description": _description(variant),
        "generationTool": _GENERATION_TOOL,
        "variableNamingConvention": "flat",
    })
    if not fmi3:
        root.set("numberOfEventIndicators", "0")
    cs = ET.SubElement(root, "CoSimulation", {
        "modelIdentifier": variant.model_identifier,
        "canHandleVariableCommunicationStepSize": "false",
        ("canGetAndSetFMUState" if fmi3 else "canGetAndSetFMUstate"): "true",
        ("canSerializeFMUState" if fmi3 else "canSerializeFMUstate"): "true",
    })
    if fmi3:
        cs.set("hasEventMode", "false")
    else:
        files = ET.SubElement(cs, "SourceFiles")
        for name in c_files:
            ET.SubElement(files, "File", {"name": name})
    categories = ET.SubElement(root, "LogCategories")
    ET.SubElement(categories, "Category", {"name": "logStatusError", "description": "Why a call failed"})
    ET.SubElement(root, "DefaultExperiment", {"startTime": "0.0", "stepSize": STEP_SIZE_S})
    model_variables = ET.SubElement(root, "ModelVariables")
    if fmi3:
        ET.SubElement(model_variables, "Float64", {"name": "time", "valueReference": "0", "causality": "independent",
                                                   "variability": "continuous", "description": "Simulation time, s"})
    outputs = []
    for index, v in enumerate(variables, start=1):
        attributes = {"name": v.name, "valueReference": str(v.value_reference), "causality": v.causality,
                      "variability": "fixed" if v.causality == "parameter" else "discrete",
                      "description": v.description}
        start = {} if v.causality == "output" else {"start": v.start}
        if fmi3:
            ET.SubElement(model_variables, "Float64" if v.type == "REAL" else "Int32", {**attributes, **start})
        else:
            scalar = ET.SubElement(model_variables, "ScalarVariable", attributes)
            ET.SubElement(scalar, "Real" if v.type == "REAL" else "Integer", start)
        if v.causality == "output":
            outputs.append((index, v.value_reference))
    structure = ET.SubElement(root, "ModelStructure")
    if fmi3:
        for element in ("Output", "InitialUnknown"):
            for _, vr in outputs:
                ET.SubElement(structure, element, {"valueReference": str(vr)})
    else:
        for element in ("Outputs", "InitialUnknowns"):
            unknowns = ET.SubElement(structure, element)
            for index, _ in outputs:
                ET.SubElement(unknowns, "Unknown", {"index": str(index)})
    return _xml_bytes(root)


def _build_description(variant: Variant, c_files: Iterable[str]) -> bytes:
    root = ET.Element("fmiBuildDescription", {"fmiVersion": "3.0"})
    configuration = ET.SubElement(root, "BuildConfiguration", {"modelIdentifier": variant.model_identifier})
    file_set = ET.SubElement(configuration, "SourceFileSet", {"language": "C99",
                                                               "compilerOptions": "-ffp-contract=off"})
    for name in c_files:
        ET.SubElement(file_set, "SourceFile", {"name": name})
    return _xml_bytes(root)


def _xml_bytes(root: ET.Element) -> bytes:
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"


def _write_zip(path: Path, stage: Path) -> None:
    """Zip ``stage`` into ``path`` atomically, with fixed timestamps (the same inputs give the same bytes)."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f, zipfile.ZipFile(f, "w", zipfile.ZIP_DEFLATED) as zf:
            for file in sorted(p for p in stage.rglob("*") if p.is_file()):
                info = zipfile.ZipInfo(file.relative_to(stage).as_posix(), date_time=(1980, 1, 1, 0, 0, 0))
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = 0o644 << 16
                zf.writestr(info, file.read_bytes())
        os.chmod(tmp, 0o644)  # mkstemp's 0600: the FMU is an ordinary file of the build
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def build_variant(variant: Variant, out_dir: Path, variables: Sequence[Variable] | None = None) -> Path:
    """Build one variant's FMU into ``out_dir``; return its path.

    Raises:
        BuildError: no compiler, not Linux x86-64, or the compiler failed (its output in the message).
    """
    _check_platform()
    variables = read_variables() if variables is None else variables
    sources = _sources(variant)
    guid = _guid(variant, sources)
    with tempfile.TemporaryDirectory(prefix="fmu_pitch_law.") as tmp:
        stage = Path(tmp) / "fmu"
        src = stage / "sources"
        src.mkdir(parents=True)
        for path in sources:
            shutil.copyfile(path, src / path.name)
        (src / "pitch_config.h").write_text(_config_header(variant, guid))
        c_files = sorted(p.name for p in sources if p.suffix == ".c")
        binary_dir = stage / "binaries" / _PLATFORM[variant.fmi_version]
        binary_dir.mkdir(parents=True)
        binary = binary_dir / f"{variant.model_identifier}.so"
        command = [_compiler(), *CFLAGS, "-I", str(src), "-o", str(binary), *(str(src / c) for c in c_files), "-lm"]
        done = subprocess.run(command, capture_output=True, text=True)
        if done.returncode != 0:
            raise BuildError(f"{variant.name}: the compiler failed ({' '.join(command)}):\n{done.stderr}")
        (stage / "modelDescription.xml").write_bytes(_model_description(variant, guid, variables, c_files))
        if variant.fmi_version == "3.0":
            (src / "buildDescription.xml").write_bytes(_build_description(variant, c_files))
        out_dir.mkdir(parents=True, exist_ok=True)
        path = out_dir / f"{variant.model_identifier}.fmu"
        _write_zip(path, stage)
    return path


def build(out_dir: str | Path = DEFAULT_OUT, variants: Iterable[str] = DEFAULT_VARIANTS) -> dict[str, Path]:
    """Build the FMUs of ``variants`` (names as in the module docstring) into ``out_dir``.

    Returns:
        variant name -> the FMU's path.

    Raises:
        ValueError: an unknown variant name.
        BuildError: the FMUs cannot be built here.
    """
    parsed = {v.name: v for v in map(Variant.parse, variants)}
    variables = read_variables()
    out = Path(out_dir)
    with ThreadPoolExecutor(max_workers=min(len(parsed), os.cpu_count() or 1) or 1) as pool:  # compilers in parallel
        paths = {name: pool.submit(build_variant, v, out, variables) for name, v in parsed.items()}
        return {name: future.result() for name, future in paths.items()}


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"output folder (default: {DEFAULT_OUT})")
    parser.add_argument("--variant", action="append", dest="variants", metavar="NAME",
                        help=f"a variant to build, repeatable (default: {' '.join(DEFAULT_VARIANTS)})")
    args = parser.parse_args(argv)
    try:
        built = build(args.out, args.variants or DEFAULT_VARIANTS)
    except (ValueError, BuildError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    for name, path in built.items():
        print(f"{name}: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
