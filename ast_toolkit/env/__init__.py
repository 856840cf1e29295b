"""Gymnasium environments (registered when ``ast_toolkit`` is imported, see :data:`ast_toolkit.ENV_ID`)."""

from ast_toolkit import ENV_ID

__all__ = ["ENV_ID"]
