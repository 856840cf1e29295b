"""The wording of a bad scenario: one line a problem, naming the file, the key, the value and what is allowed.

pydantic reports a failed validation as a list of errors, each with a location, a type and the
input. :func:`validate` turns them into a :class:`ScenarioError`: one :class:`Problem` an error, in
pydantic's order, written ``<source>: key 'k': value v: what`` (or ``<source>: keys 'a' (1) and 'b'
(2): rule`` for a rule between two keys). For pydantic's own error types, what is allowed is read
from the field the location points at (:mod:`~ast_toolkit.scenario.fields`), so a message gives both
bounds of a range. The models' validators raise errors of these types of their own:

* ``cross_key`` (:func:`cross_key`): a rule between keys; the message names both, with their values;
* ``requirement`` (:func:`requirement_error`): a requirement that does not parse, or a name used
  twice or that names no requirement, at the key given;
* ``params_value``: a bad value inside ``[campaign.params]``, at its path in that free table;
* ``control_character``, ``port_range``: their message as raised, after the key and the value.
"""

from __future__ import annotations

import reprlib
import typing
from dataclasses import dataclass
from typing import Any, Literal, TypeVar

from pydantic import BaseModel, ValidationError
from pydantic.fields import FieldInfo
from pydantic_core import PydanticCustomError

from ast_toolkit.scenario.fields import (
    SLUG_TEXT,
    base_type,
    choices,
    extra,
    is_slug,
    max_len,
    model_of,
    range_text,
)

_SHOW = reprlib.Repr()
_SHOW.maxstring = 60
_SHOW.maxother = 60
_SHOW.maxlevel = 3

M = TypeVar("M", bound=BaseModel)


class ScenarioError(ValueError):
    """A scenario file that cannot be used; the message says where and why.

    Attributes:
        problems: each problem found, in order: the dotted key (or keys), the value as shown, and
            what is allowed.
    """

    def __init__(self, message: str, problems: list[Problem] | None = None):
        super().__init__(message)
        self.problems: list[Problem] = problems or []


@dataclass(frozen=True)
class Problem:
    """One bad key of a scenario: ``key`` (dotted; for a rule between keys, ``between_keys``, both
    keys with their values), ``shown`` (the value as the message shows it, or ``""``) and ``what``
    (what is wrong, what is allowed)."""

    key: str
    shown: str
    what: str
    between_keys: bool = False

    def text(self) -> str:
        """``key 'k': value v: what`` (the form every line of a :class:`ScenarioError` takes)."""
        if self.between_keys:
            return f"keys {self.key}: {self.what}"
        value = f": value {self.shown}" if self.shown else ""
        return f"key '{self.key}'{value}: {self.what}"


def cross_key(rule: str, *keys: tuple[str, Any]) -> PydanticCustomError:
    """An error between keys: ``rule`` with ``{0}``, ``{1}`` for the keys' full names (relative
    names in ``keys``, completed with the section's location when the message is written)."""
    return PydanticCustomError("cross_key", "{rule}", {"rule": rule, "keys": keys})


def requirement_error(key: str, message: str) -> PydanticCustomError:
    """An error about a requirement, at ``key`` (dotted, relative to the scenario; ``"formula"``,
    relative to the requirement that raises it)."""
    return PydanticCustomError("requirement", "{message}", {"message": message, "key": key})


def validate(model: type[M], data: dict[str, Any], source: str) -> M:
    """``model.model_validate(data)``, or a :class:`ScenarioError` naming ``source`` and every problem.

    Args:
        model: the root model (:class:`~ast_toolkit.scenario.models.Scenario`): error locations are
            relative to it.
        data: the parsed scenario mapping.
        source: what the messages name (the file, or ``<updates>``).
    """
    try:
        return model.model_validate(data)
    except ValidationError as err:
        problems = [_problem(e, model) for e in err.errors()]
        raise ScenarioError("\n".join(f"{source}: {p.text()}" for p in problems), problems) from None
    except RecursionError:
        raise ScenarioError(f"{source}: nested too deeply to validate") from None


def _field_at(root: type[BaseModel], loc: tuple[Any, ...]) -> FieldInfo | None:
    """The field a validation error's location points at (None inside ``params`` or unknown keys)."""
    model: type[BaseModel] | None = root
    field = None
    for part in loc:
        if isinstance(part, int):  # an entry of a list of tables: [[requirements]]
            continue
        if model is None or part not in model.model_fields:
            return None
        field = model.model_fields[part]
        model = model_of(field.annotation)
    return field


def _what_allowed(field: FieldInfo) -> str:
    """What a field takes, as the error messages say it (``must be ...``)."""
    base = base_type(field)
    if typing.get_origin(base) is Literal:
        return f"must be {choices(typing.get_args(base))}"
    if base is bool:
        return "must be true or false"
    if base in (int, float):
        kind = "an integer" if base is int else "a number"
        rng = range_text(field, doc=False)
        return f"must be {kind}" + (f" {rng}" if rng else "")
    if base is str:
        lengths = {type(m).__name__: m for m in field.metadata}
        if is_slug(field):
            return f"must be {SLUG_TEXT}, 1 to {max_len(field)} characters"
        shape = extra(field).get("shape")
        if shape is not None and "MaxLen" in lengths:  # a pattern with a length: say both
            return f"must be {shape}, at most {lengths['MaxLen'].max_length} characters"
        if "MaxLen" in lengths:
            low = lengths["MinLen"].min_length if "MinLen" in lengths else 0
            return f"must be a string of {low} to {lengths['MaxLen'].max_length} characters"
        return f"must be {shape}" if shape is not None else "must be a string"
    if base is dict or typing.get_origin(base) is dict:
        return "must be a table"
    if isinstance(base, type) and issubclass(base, BaseModel):
        return "must be a table"
    return "has the wrong type"


def _key_text(key: str) -> str:
    """A key as messages show it: control and other unprintable characters escaped."""
    return key if key.isprintable() else repr(key)[1:-1]


def _problem(e: dict[str, Any], root: type[BaseModel]) -> Problem:
    loc = tuple(_key_text(str(p)) for p in e["loc"])
    key = ".".join(loc) or "(top level)"
    kind = e["type"]
    value = e.get("input")
    shown = "a table" if isinstance(value, dict) else _SHOW.repr(value)
    ctx = e.get("ctx") or {}
    if kind == "extra_forbidden":
        return Problem(key, "", "unknown key (check the spelling; `ast-toolkit scenario init FILE` writes every key)")
    if kind == "cross_key":
        names = [".".join((*loc, k)) for k, _ in ctx["keys"]]
        both = " and ".join(f"'{n}' ({_SHOW.repr(v)})" for n, (_, v) in zip(names, ctx["keys"], strict=True))
        return Problem(both, "", ctx["rule"].format(*names), between_keys=True)
    if kind == "params_value":
        path = tuple(_key_text(p) for p in ctx.get("path", ()))
        inner = ".".join((*loc, *path))
        return Problem(inner, _SHOW.repr(ctx["value"]) if "value" in ctx else "", e["msg"])
    if kind == "requirement":
        return Problem(".".join((*loc, ctx["key"])) if ctx["key"] == "formula" else ctx["key"], "", e["msg"])
    if kind in ("control_character", "port_range"):
        return Problem(key, shown, e["msg"])
    field = _field_at(root, tuple(e["loc"]))
    if field is None:
        return Problem(key, shown, e["msg"].replace("Input should be", "must be"))
    what = _what_allowed(field)
    if kind == "finite_number":
        what = what.replace("must be a number", "must be a finite number")
    return Problem(key, shown, what)
