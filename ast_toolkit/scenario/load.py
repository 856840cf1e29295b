"""Loading a scenario: a TOML file, its bytes or a parsed mapping in, a validated :class:`Scenario` out.

Each step that can fail on a user's file raises :class:`~ast_toolkit.scenario.errors.ScenarioError`
naming it: a file that is missing or unreadable, bytes that are not UTF-8, text that is not TOML (or
nests too deeply to parse), and a mapping the models refuse. Nothing in a scenario file is ever
evaluated as code. Dotted-key updates of a loaded scenario are :meth:`Scenario.with_updates`.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from ast_toolkit.scenario.errors import ScenarioError, validate
from ast_toolkit.scenario.models import Scenario


def scenario_from_dict(data: dict[str, Any], source: str = "<scenario>") -> Scenario:
    """Validate a parsed scenario mapping; raise :class:`ScenarioError` naming ``source``."""
    return validate(Scenario, data, source)


def scenario_from_bytes(raw: bytes, source: str = "<scenario>") -> Scenario:
    """Parse and validate the bytes of a TOML scenario file; raise :class:`ScenarioError` naming ``source``."""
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
    return scenario_from_dict(data, source)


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
    return scenario_from_bytes(raw, str(path))
