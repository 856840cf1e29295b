"""What every command shares: the consoles, the one-line user error, the scenario loader, the
``--param KEY=VALUE`` parser, the pre-flight check and the scripted attacks' builder."""

from __future__ import annotations

import inspect
import math
from pathlib import Path
from typing import Any

import typer
from rich.console import Console
from rich.text import Text

from ast_toolkit.lanelaw import LawError
from ast_toolkit.lanes import lane_laws
from ast_toolkit.scenario import DEFAULT_SCENARIO_PATH, Scenario, ScenarioError, load_scenario

#: SCENARIO when none is given: the documented default, shipped inside the package.
SCENARIO_HELP = f"scenario TOML file (default: the packaged {DEFAULT_SCENARIO_PATH.name})"

console = Console()
err_console = Console(stderr=True, soft_wrap=True)


class UsageError(Exception):
    """A mistake the user can fix: reported as one message, exit code 2."""


def fail(message: str) -> None:
    """Print ``error: message`` on stderr and exit with code 2."""
    err_console.print(Text.assemble(("error: ", "bold red"), message), highlight=False)
    raise typer.Exit(2)


def warn(message: str) -> None:
    """Print ``warning: message`` on stderr."""
    err_console.print(Text.assemble(("warning: ", "bold yellow"), message), highlight=False)


def load(path: Path | None) -> Scenario:
    """The scenario at ``path`` (None: the packaged default), its lanes' laws built and checked; a
    scenario error, or a lane law that cannot be built (not registered, refusing its parameters, an FMU
    that does not fit), exits with code 2."""
    where = DEFAULT_SCENARIO_PATH if path is None else path
    try:
        scenario = load_scenario(where)
        lane_laws(scenario)
    except ScenarioError as err:
        fail(str(err))
        raise  # unreachable
    except LawError as err:
        fail(f"{where}: {err}")
        raise  # unreachable
    return scenario


def parse_param(item: str, what: str) -> tuple[str, bool | int | float | str | None]:
    """One ``--param KEY=VALUE``: true/false/none, an integer, a finite number, else a string.

    Raises:
        UsageError: no ``=``, no key, or a number that is not finite (``inf``, ``nan``).
    """
    key, sep, value = item.partition("=")
    if not sep or not key:
        raise UsageError(f"--param {item!r}: expected KEY=VALUE ({what})")
    low = value.strip().lower()
    if low in ("true", "false"):
        return key, low == "true"
    if low == "none":
        return key, None
    try:
        return key, int(value)
    except ValueError:
        pass
    try:
        number = float(value)
    except ValueError:
        return key, value
    if not math.isfinite(number):
        raise UsageError(f"--param {key}={value}: must be a finite number")
    return key, number


def preflight(sc: Scenario, where: Path) -> None:
    """Before anything flies: the nominal start must trim (else UsageError naming the keys), each
    lane's law must compute a first frame (else UsageError naming the lane), and a warning on stderr
    when the nominal approach cannot land within ``episode.max_time_s``."""
    from ast_toolkit.sim.aircraft import TrimError
    from ast_toolkit.sim.core import approach_time_warning, check_nominal_trim
    from ast_toolkit.sim.preflight import check_lanes

    try:
        check_nominal_trim(sc)
        check_lanes(sc)
    except (TrimError, LawError) as err:
        raise UsageError(f"{where}: {err}") from None
    warning = approach_time_warning(sc)
    if warning is not None:
        warn(f"{where}: {warning}")


def build_attack(kind: str, params: list[str], frame_s: float):
    """The scripted attack ``kind`` with its ``--param KEY=VALUE`` numbers.

    Raises:
        UsageError: an unknown attack, a parameter it does not take, a value it refuses.
    """
    from ast_toolkit.policies.attacks import ATTACKS

    if kind not in ATTACKS:
        raise UsageError(f"--attack {kind!r}: unknown attack; allowed: {', '.join(ATTACKS)}")
    factory = ATTACKS[kind]
    accepted = [
        name for name, p in inspect.signature(factory.__init__).parameters.items()
        if name not in ("self", "kw", "frame_s") and p.kind is not inspect.Parameter.VAR_KEYWORD
    ]
    if kind != "bounce":
        accepted.append("start_s")
    kwargs: dict[str, Any] = {}
    for item in params:
        key, parsed = parse_param(item, "an attack parameter")
        if key not in accepted:
            raise UsageError(f"--param {key!r}: not a parameter of attack {kind!r}; allowed: {', '.join(accepted)}")
        if isinstance(parsed, str | bool):
            raise UsageError(f"--param {item}: expected a number")
        kwargs[key] = parsed
    try:
        return factory(frame_s=frame_s, **kwargs)
    except ValueError as err:  # the attack's own checks: finite numbers, counts >= 1, durations > 0
        raise UsageError(f"--attack {kind} --param {err}") from None
