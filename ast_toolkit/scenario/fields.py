"""What a scenario key allows, read back from its declaration.

The error messages (:mod:`~ast_toolkit.scenario.errors`, ``must be a number between 200.0 and
3000.0``) and the documented default file (:mod:`~ast_toolkit.scenario.template`, ``Allowed: 200.0
to 3000.0.``) both say what a key takes. They read it here, from the pydantic field the models
declare (its annotation, its constraints and the ``note``, ``example`` and ``shape`` the models'
field helper stores in ``json_schema_extra``), so the two wordings cannot disagree about a range.
"""

from __future__ import annotations

import json
import types
import typing
from typing import Any

import annotated_types
from pydantic import BaseModel, Field
from pydantic.fields import FieldInfo

#: A scenario name is used in folder names (``runs/<name>-<agent>-seed<N>``): a slug, never a path.
SLUG_PATTERN = r"^[A-Za-z0-9_-][A-Za-z0-9._-]*$"
SLUG_TEXT = "a name of letters, digits, '-', '_' and '.', not starting with '.' (no '/')"


def extra(field: FieldInfo) -> dict[str, Any]:
    """The documentation a field carries besides its description: ``note`` (what follows the
    allowed values in the documented file), ``example`` (shown commented out when the default is
    None) and ``shape`` (what a string with a pattern looks like); each key only where it is set."""
    return field.json_schema_extra if isinstance(field.json_schema_extra, dict) else {}


def model_of(annotation: Any) -> type[BaseModel] | None:
    """The model a field's annotation holds (a section, or the entries of a list), or None."""
    for arg in (annotation, *typing.get_args(annotation)):
        if isinstance(arg, type) and issubclass(arg, BaseModel):
            return arg
    return None


def base_type(field: FieldInfo) -> Any:
    """A field's type without its ``| None``."""
    ann = field.annotation
    if isinstance(ann, types.UnionType) or typing.get_origin(ann) is typing.Union:
        args = [a for a in typing.get_args(ann) if a is not type(None)]
        ann = args[0]
    return ann


def bounds(field: FieldInfo) -> tuple[Any, bool, Any, bool]:
    """(low, low excluded, high, high excluded) of a numeric field; None where unbounded."""
    lo = hi = None
    lo_open = hi_open = False
    for m in field.metadata:
        if isinstance(m, annotated_types.Ge):
            lo = m.ge
        elif isinstance(m, annotated_types.Gt):
            lo, lo_open = m.gt, True
        elif isinstance(m, annotated_types.Le):
            hi = m.le
        elif isinstance(m, annotated_types.Lt):
            hi, hi_open = m.lt, True
    if base_type(field) is float:
        lo, hi = (None if v is None else float(v) for v in (lo, hi))
    return lo, lo_open, hi, hi_open


def range_text(field: FieldInfo, doc: bool) -> str:
    """``200.0 to 3000.0`` (doc) / ``between 200.0 and 3000.0``; ``> 0.0 and <= 30.0``; ``>= 0``."""
    lo, lo_open, hi, hi_open = bounds(field)
    if lo is not None and hi is not None:
        if not lo_open and not hi_open:
            return f"{lo} to {hi}" if doc else f"between {lo} and {hi}"
        return f"{'>' if lo_open else '>='} {lo} and {'<' if hi_open else '<='} {hi}"
    if lo is not None:
        return f"{'>' if lo_open else '>='} {lo}"
    if hi is not None:
        return f"{'<' if hi_open else '<='} {hi}"
    return ""


def choices(values: tuple[Any, ...]) -> str:
    """``"a"``, ``"a" or "b"``, ``"a", "b" or "c"``: the values of a literal, as TOML writes them."""
    shown = [json.dumps(v) for v in values]
    return shown[0] if len(shown) == 1 else f"{', '.join(shown[:-1])} or {shown[-1]}"


def is_slug(field: FieldInfo) -> bool:
    """Whether a string field takes a slug (:data:`SLUG_PATTERN`), a name that becomes a path."""
    return any(getattr(m, "pattern", None) == SLUG_PATTERN for m in field.metadata)


def max_len(field: FieldInfo) -> int:
    """The most characters a string field takes."""
    return next(m.max_length for m in field.metadata if isinstance(m, annotated_types.MaxLen))


def declared(default: Any = ..., description: str = "", *, note: str | None = None, example: Any = None,
           shape: str | None = None, **constraints: Any) -> Any:
    """A scenario key's declaration (a pydantic ``Field``) with its documentation: ``description`` (meaning and unit), ``note`` (what follows
    the allowed values in the documented file), ``example`` (shown commented out when the
    default is None) and ``shape`` (what a string with a pattern looks like, for error messages)."""
    extra = {k: v for k, v in (("note", note), ("example", example), ("shape", shape)) if v is not None}
    kwargs: dict[str, Any] = {"description": description, **constraints}
    if extra:
        kwargs["json_schema_extra"] = extra
    if callable(default) and isinstance(default, type):
        return Field(default_factory=default, **kwargs)
    return Field(default, **kwargs)
