"""``ast-toolkit scenario init`` and ``check``: write the documented default, check a file."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ast_toolkit.cli.common import console, fail, load

scenario_app = typer.Typer(help="Scenario files: write the documented default, check one without flying it.",
                           no_args_is_help=True)


@scenario_app.command("init")
def scenario_init(
    files: Annotated[list[Path], typer.Argument(help="scenario file(s) to write, e.g. my_scenario.toml")],
    force: Annotated[bool, typer.Option(help="overwrite a file that exists")] = False,
) -> None:
    """Write the documented default scenario: every key with its meaning, unit, range and default.

    The text is generated from the scenario models (ast_toolkit/scenario/models.py), so it is also how the
    repository's scenarios/a320_landing.toml and the packaged copy are regenerated after a key
    changes: ast-toolkit scenario init --force scenarios/a320_landing.toml ast_toolkit/data/a320_landing.toml
    """
    from ast_toolkit.fileio import atomic_write_text
    from ast_toolkit.scenario import default_scenario_toml

    for path in files:
        if path.exists() and not force:
            fail(f"{path}: exists already; --force overwrites it")
        if path.is_dir():
            fail(f"{path}: is a folder; name the scenario file to write")
        if not path.parent.is_dir():
            fail(f"{path}: cannot be written ({path.parent} is not a folder)")
    text = default_scenario_toml()
    for path in files:
        try:
            atomic_write_text(path, text)
        except OSError as err:
            fail(f"{path}: cannot be written ({err.strerror or err})")
        console.print(f"written: {path}", highlight=False, soft_wrap=True)


@scenario_app.command("check")
def scenario_check(
    file: Annotated[Path, typer.Argument(help="scenario TOML file to validate")],
) -> None:
    """Validate a scenario file without flying it: exit 0 with one OK line, or 2 with the error."""
    sc = load(file)
    console.print(f"{file}: OK (scenario {sc.name!r}: every key known, typed and in range)",
                  highlight=False, soft_wrap=True)
