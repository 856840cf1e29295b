"""The ``ast-toolkit`` command. It owns the console: library code never prints.

One module per command group, each over small functions; this one builds the app from them:

- :mod:`~ast_toolkit.cli.common`: the consoles, user errors, the scenario loader, ``--param``;
- :mod:`~ast_toolkit.cli.simulate`: ``simulate``;
- :mod:`~ast_toolkit.cli.campaigns`: ``run`` and ``compare``;
- :mod:`~ast_toolkit.cli.traces`: ``replay``, ``view`` and ``trace``;
- :mod:`~ast_toolkit.cli.report`: ``report``;
- :mod:`~ast_toolkit.cli.agents`: ``agents``;
- :mod:`~ast_toolkit.cli.bench`: ``bench sim | workers | trace | ray | sac-pendulum | mutants | mechanisms``;
- :mod:`~ast_toolkit.cli.scenario`: ``scenario init | check``.
"""

from __future__ import annotations

import sys
from typing import Annotated, Any

import typer
import typer.core
from rich.text import Text

from ast_toolkit import __version__
from ast_toolkit.cli.agents import agents
from ast_toolkit.cli.bench import bench_app
from ast_toolkit.cli.campaigns import compare, run
from ast_toolkit.cli.common import console, err_console
from ast_toolkit.cli.report import report
from ast_toolkit.cli.scenario import scenario_app
from ast_toolkit.cli.simulate import simulate
from ast_toolkit.cli.traces import replay, trace_cmd, view
from ast_toolkit.lanelaw import LawError

#: The command-line parser's exceptions (click's, or the copy of click that typer vendors). Only the
#: names every typer of the pinned range has are used: ``UsageError`` there, ``Abort`` from typer itself.
_click_errors = sys.modules[typer.BadParameter.__module__]
_UsageError = _click_errors.UsageError
_NoArgsIsHelp = getattr(_click_errors, "NoArgsIsHelpError", ())


class _Cli(typer.core.TyperGroup):
    """The root command: a mistake on the command line (bad option, value out of range, missing
    argument) is one line on stderr, ``error: ...``, and exit code 2, as every other user error."""

    def main(self, args: Any = None, prog_name: str | None = None, complete_var: str | None = None,
             standalone_mode: bool = True, **extra: Any) -> Any:
        try:
            rv = super().main(args=args, prog_name=prog_name, complete_var=complete_var,
                              standalone_mode=False, **extra)
        except _NoArgsIsHelp as err:
            typer.echo(err.ctx.get_help() if err.ctx else str(err))
            code = err.exit_code
        except _UsageError as err:
            where = err.ctx.command_path if err.ctx else "ast-toolkit"
            err_console.print(Text.assemble(("error: ", "bold red"), f"{err.format_message()} (see `{where} --help`)"),
                              highlight=False)
            code = 2
        except LawError as err:  # a lane law that cannot be built where no caller named the scenario file
            err_console.print(Text.assemble(("error: ", "bold red"), str(err)), highlight=False)
            code = 2
        except typer.Abort:  # Ctrl-C or end of input at a prompt
            err_console.print("aborted")
            code = 1
        else:
            code = rv if isinstance(rv, int) else 0
        if standalone_mode:
            sys.exit(code)
        return code


app = typer.Typer(
    cls=_Cli,
    help="Adaptive stress testing of a COM/MON fly-by-wire pitch law on a JSBSim A320 landing.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
# In the order `ast-toolkit --help` lists them.
app.command()(simulate)
app.command()(run)
app.command()(agents)
app.command()(compare)
app.command()(replay)
app.command()(view)
app.command()(report)
app.command("trace")(trace_cmd)
app.add_typer(bench_app, name="bench")
app.add_typer(scenario_app, name="scenario")


def _version(value: bool) -> None:
    if value:
        console.print(f"ast-toolkit {__version__}", highlight=False)
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[bool, typer.Option("--version", callback=_version, is_eager=True,
                                          help="print the version and exit")] = False,
) -> None:
    """Adaptive stress testing of a COM/MON fly-by-wire pitch law on a JSBSim A320 landing."""


def main() -> None:
    app()
