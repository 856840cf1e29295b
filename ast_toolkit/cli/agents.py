"""``ast-toolkit agents``: the attackers, their parameterisation and hyper-parameters."""

from __future__ import annotations

import inspect

from rich.table import Table

from ast_toolkit.cli.common import console


def agents() -> None:
    """List the attackers, their default parameterisation and hyper-parameters."""
    from ast_toolkit.agents import AGENTS
    from ast_toolkit.agents.base import default_text

    table = Table(title="attackers")
    for col in ("name", "default policy", "hyper-parameters (defaults)", "source"):
        table.add_column(col)
    for name in sorted(AGENTS):
        cls = AGENTS[name]
        params = ", ".join(f"{k}={default_text(v)}" for k, v in cls.Config.model_fields.items())
        doc = (inspect.getmodule(cls).__doc__ or "").strip().splitlines()[0]
        table.add_row(name, cls.default_policy, params, doc)
    console.print(table)
