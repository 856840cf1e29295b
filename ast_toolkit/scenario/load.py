"""Loading a scenario: a TOML file, its bytes or a parsed mapping in, a validated :class:`Scenario` out.

Each step that can fail on a user's file raises :class:`~ast_toolkit.scenario.errors.ScenarioError`
naming it: a file that is missing or unreadable, bytes that are not UTF-8, text that is not TOML (or
nests too deeply to parse), and a mapping the models refuse. Nothing in a scenario file is ever
evaluated as code. Dotted-key updates of a loaded scenario are :meth:`Scenario.with_updates`.

A lane's FMU (``[fcc.com] fmu`` or ``[fcc.mon] fmu``) is named relative to the scenario file: loading
the file makes the path absolute and fills in ``fmu_sha256`` from the FMU's bytes (or checks it,
where the file gives it), so the loaded scenario names exactly one FMU wherever it travels (a run
folder, a trace, a worker). The FMU itself is checked when a lane is built from it
(:mod:`ast_toolkit.lanes`).
"""

from __future__ import annotations

import hashlib
import tomllib
from pathlib import Path
from typing import Any

from ast_toolkit.scenario.errors import ScenarioError, validate
from ast_toolkit.scenario.models import Scenario


def scenario_from_dict(data: dict[str, Any], source: str = "<scenario>") -> Scenario:
    """Validate a parsed scenario mapping; raise :class:`ScenarioError` naming ``source``."""
    return validate(Scenario, data, source)


def resolve_fmus(data: dict[str, Any], base_dir: Path, source: str) -> dict[str, Any]:
    """``data`` with each lane's ``fmu`` made absolute against ``base_dir`` and its ``fmu_sha256``
    filled in (or checked) from the file.

    Raises:
        ScenarioError: an FMU file that is missing or unreadable, or whose digest is not the one given.
    """
    fcc = data.get("fcc")
    if not isinstance(fcc, dict):
        return data
    for lane in ("com", "mon"):
        table = fcc.get(lane)
        if not isinstance(table, dict) or not isinstance(table.get("fmu"), str) or not table["fmu"]:
            continue
        path = Path(table["fmu"])
        if not path.is_absolute():
            path = (base_dir / path).resolve()
        key = f"fcc.{lane}.fmu"
        try:
            raw = path.read_bytes()
        except FileNotFoundError:
            raise ScenarioError(f"{source}: key {key!r}: value {table['fmu']!r}: FMU file not found ({path})") from None
        except OSError as err:
            raise ScenarioError(f"{source}: key {key!r}: value {table['fmu']!r}: cannot read the FMU "
                                f"({err.strerror or err})") from None
        digest = hashlib.sha256(raw).hexdigest()
        given = table.get("fmu_sha256")
        if isinstance(given, str) and given != digest:
            raise ScenarioError(f"{source}: key 'fcc.{lane}.fmu_sha256': value {given!r}: the FMU {path} has "
                                f"SHA-256 {digest}")
        fcc[lane] = {**table, "fmu": str(path), "fmu_sha256": digest}
    return data


def scenario_from_bytes(raw: bytes, source: str = "<scenario>", base_dir: Path | None = None) -> Scenario:
    """Parse and validate the bytes of a TOML scenario file; raise :class:`ScenarioError` naming ``source``.

    ``base_dir`` is the folder relative FMU paths start from (:func:`resolve_fmus`); None leaves
    them as they are."""
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        raise ScenarioError(f"{source}: not UTF-8 text ({err.reason} at byte {err.start})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ScenarioError(f"{source}: not valid TOML: {err}") from None
    except RecursionError:
        raise ScenarioError(f"{source}: not valid TOML: arrays or tables nested too deeply") from None
    except Exception as err:  # noqa: BLE001 - any other parser failure is a bad file too
        raise ScenarioError(f"{source}: not valid TOML: {type(err).__name__}: {err}") from None
    if base_dir is not None:
        data = resolve_fmus(data, base_dir, source)
    return scenario_from_dict(data, source)


def read_params_file(path: str | Path) -> dict[str, Any]:
    """An attacker's hyper-parameters from a TOML file holding what ``[campaign.params]`` holds.

    Raises:
        ScenarioError: the file is missing, is not TOML, or holds what ``[campaign.params]`` refuses.
    """
    path = Path(path)
    try:
        data = tomllib.loads(path.read_bytes().decode("utf-8"))
    except FileNotFoundError:
        raise ScenarioError(f"{path}: parameters file not found") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError, RecursionError) as err:
        raise ScenarioError(f"{path}: not a readable TOML file of [campaign.params] keys: {err}") from None
    scenario_from_dict({"campaign": {"params": data}}, str(path))  # the rules of [campaign.params]
    return data


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a TOML scenario file.

    Raises:
        ScenarioError: the file is missing, is not TOML, or holds a bad key or value.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise ScenarioError(f"{path}: scenario file not found") from None
    except OSError as err:
        raise ScenarioError(f"{path}: cannot read scenario file ({err.strerror or err})") from None
    return scenario_from_bytes(raw, str(path), base_dir=path.parent)
