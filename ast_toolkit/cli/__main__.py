"""``python -m ast_toolkit.cli``: the ``ast-toolkit`` command."""

from ast_toolkit.cli import main

main()
