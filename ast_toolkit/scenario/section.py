"""The base of every scenario section: strict, frozen, finite, no unknown key, no control character.

:class:`Section` is the pydantic base of the models (:mod:`~ast_toolkit.scenario.models`,
:mod:`~ast_toolkit.scenario.fcc`); :func:`check_params` checks the free-form tables an attacker
or a lane law reads (``[campaign.params]``, a law's ``params``) as far as data can be checked
without the code that reads them.
"""

from __future__ import annotations

import math
from typing import Any

from pydantic import BaseModel, ConfigDict, ValidationInfo, field_validator
from pydantic_core import PydanticCustomError

#: How deep ``[campaign.params]`` values may nest (tables in arrays in tables ...).
MAX_PARAMS_DEPTH = 16


def control_free(text: str, allowed: str = "") -> None:
    for ch in text:
        if (ord(ch) < 0x20 or ord(ch) == 0x7F) and ch not in allowed:
            raise PydanticCustomError(
                "control_character", f"must not hold control characters (found U+{ord(ch):04X})"
            )


def check_params(value: Any, path: tuple[str, ...] = ()) -> None:
    """Finite numbers, strings without control characters, at most MAX_PARAMS_DEPTH levels (iterative)."""
    stack: list[tuple[Any, tuple[str, ...]]] = [(value, path)]
    while stack:
        node, where = stack.pop()
        if len(where) > MAX_PARAMS_DEPTH:
            raise PydanticCustomError("params_value", "nested more than {depth} levels deep",
                                      {"depth": MAX_PARAMS_DEPTH, "path": where[:MAX_PARAMS_DEPTH]})
        if isinstance(node, dict):
            for k in node:  # keys are strings too: they reach messages, run.json and the console
                try:
                    control_free(str(k))
                except PydanticCustomError as err:
                    raise PydanticCustomError("params_value", "a key " + err.message(),
                                              {"path": (*where, str(k))}) from None
            stack.extend((v, (*where, str(k))) for k, v in node.items())
        elif isinstance(node, list):
            stack.extend((v, (*where, str(i))) for i, v in enumerate(node))
        elif isinstance(node, float) and not math.isfinite(node):
            raise PydanticCustomError("params_value", "must be a finite number", {"path": where, "value": node})
        elif isinstance(node, str):
            try:
                control_free(node)
            except PydanticCustomError as err:
                raise PydanticCustomError("params_value", err.message(), {"path": where, "value": node}) from None


class Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)

    @field_validator("*", mode="after")
    @classmethod
    def _clean_strings(cls, value: Any, info: ValidationInfo) -> Any:
        if isinstance(value, str):
            control_free(value, allowed="\t\n" if info.field_name == "description" else "")
        return value
