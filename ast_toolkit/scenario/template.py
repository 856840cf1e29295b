"""The documented default scenario: every key with its meaning, unit, range and default value.

:func:`default_scenario_toml` writes the models (:mod:`~ast_toolkit.scenario.models`) as a commented
TOML file: their docstrings and each field's description, constraints (in the words of
:mod:`~ast_toolkit.scenario.fields`) and default, then the built-in oracles written as requirements
(:func:`oracle_requirements`), commented out. ``ast-toolkit scenario init`` writes it; it is what
``scenarios/a320_landing.toml`` and the packaged copy :data:`DEFAULT_SCENARIO_PATH` hold, and what
the documentation's scenario-keys page shows. Since it is generated, the documentation cannot drift
from what is validated.
"""

from __future__ import annotations

import math
import textwrap
import typing
from pathlib import Path
from typing import Any, Literal

import tomli_w
from pydantic import BaseModel
from pydantic.fields import FieldInfo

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
from ast_toolkit.scenario.models import Scenario

#: The documented default scenario, shipped inside the package (``ast-toolkit run`` without a
#: SCENARIO flies it). ``scenarios/a320_landing.toml`` of the repository holds the same text.
DEFAULT_SCENARIO_PATH = Path(__file__).resolve().parent.parent / "data" / "a320_landing.toml"

#: The name and description the documented default scenario file gives (an empty scenario keeps
#: the model defaults, ``"scenario"`` and ``""``; everything else is the same).
DEFAULT_NAME = "a320_landing"
DEFAULT_DESCRIPTION = (
    "A320 final approach on a 3 deg glide path in landing configuration (full flaps, gear down): "
    "flare, touchdown and ground roll, with identical COM and MON lanes."
)

_WIDTH = 100
_RULE = "# " + "-" * 99
_HEADER = """\
The default scenario: a JSBSim A320 on a 3 deg final approach from 1000 ft, flown by the nominal
operator through a dual-lane COM/MON pitch-rate law, landed and rolled out.

Every key the toolkit accepts is written here with its default value, so this file flies exactly
the same episodes as an empty scenario. Each key's comment gives its meaning, its unit and the
values allowed ("a to b" is inclusive; "> a" excludes a). Unknown keys, wrong types (no number in
quotes, no 1 for true), values out of range and numbers that are not finite are rejected with a
message naming this file, the key, the value and what is allowed.

Units are in the key names: _ft feet, _kts knots (calibrated), _deg degrees, _dps deg/s,
_fps ft/s, _s seconds, _g load factor, _hz hertz, _lbs pounds, _frames lane frames.

Written by `ast-toolkit scenario init` from the key definitions in ast_toolkit/scenario/models.py."""


def _comment(text: str) -> list[str]:
    out: list[str] = []
    for para in text.split("\n\n"):
        flat = " ".join(para.split())
        out.extend(textwrap.wrap(flat, _WIDTH - 2, break_on_hyphens=False, break_long_words=False) or [""])
        out.append("")
    return ["# " + line if line else "#" for line in out[:-1]]


def _allowed_doc(field: FieldInfo) -> str:
    base = base_type(field)
    if typing.get_origin(base) is Literal:
        return f"Allowed: {choices(typing.get_args(base))}."
    if base is bool:
        return "Allowed: true or false."
    if base in (int, float):
        rng = range_text(field, doc=True)
        return f"Allowed: {'integer, ' if base is int else ''}{rng}." if rng else ""
    if base is str:
        if is_slug(field):
            return f"Allowed: {SLUG_TEXT}, 1 to {max_len(field)} characters."
        if any(getattr(m, "pattern", None) for m in field.metadata):
            return ""
        return f"Allowed: at most {max_len(field)} characters."
    return ""


def _key_lines(key: str, field: FieldInfo, value: Any) -> list[str]:
    info = extra(field)
    text = " ".join(p for p in (field.description, _allowed_doc(field), info.get("note", "")) if p)
    lines = _comment(text)
    if value is None:
        lines += ["# " + line for line in tomli_w.dumps({key: info["example"]}).splitlines()]
    else:
        lines += tomli_w.dumps({key: value}).splitlines()
    return lines


def _section_lines(header: str, model: type[BaseModel], values: dict[str, Any], doc: str, top: bool) -> list[str]:
    lines = ["", _RULE] if top else [""]
    lines += _comment(doc)
    lines.append(f"[{header}]")
    subsections: list[str] = []
    for key, field in model.model_fields.items():
        sub = model_of(field.annotation)
        if sub is not None:
            subsections.append(key)
            continue
        if isinstance(values[key], dict):  # a free table: campaign.params
            subsections.append(key)
            continue
        lines += _key_lines(key, field, values[key])
    for key in subsections:
        field = model.model_fields[key]
        sub = model_of(field.annotation)
        info = extra(field)
        if sub is not None and "example" not in info:
            lines += _section_lines(f"{header}.{key}", sub, values[key], sub.__doc__ or "", top=False)
            continue
        lines += [""] + _comment(field.description or "") + [f"[{header}.{key}]"]
        lines += ["# " + line for line in tomli_w.dumps(info["example"]).splitlines()]
    return lines


def default_scenario_toml() -> str:
    """The documented default scenario: every key with its meaning, unit, range and default value.

    It is generated from the scenario models (their docstrings and each field's description,
    constraints and default), so the documentation cannot drift from what is validated. It loads to
    ``Scenario(name=DEFAULT_NAME, description=DEFAULT_DESCRIPTION)``.
    """
    sc = Scenario(name=DEFAULT_NAME, description=DEFAULT_DESCRIPTION)
    values = sc.model_dump()
    lines = _comment(_HEADER) + [""]
    for key, field in Scenario.model_fields.items():
        sub = model_of(field.annotation)
        if key == "requirements":
            lines += _requirements_lines(sc)
        elif sub is None:
            lines += _key_lines(key, field, values[key])
        else:
            lines += _section_lines(key, sub, values[key], sub.__doc__ or "", top=True)
    return "\n".join(lines) + "\n"


def _num(x: float) -> str:
    return f"{x:.10g}"


def oracle_requirements(sc: Scenario) -> list[dict[str, str]]:
    """The built-in oracles written as requirements, with ``sc``'s limits (name, formula,
    description): each gives the verdict of its oracle (tests/test_requirements.py checks it).

    The confirm frames and the bounce's airborne spell are ``historically`` windows over that many
    frames; the sink rate at a contact is the vertical speed of the frame before it, ``once[dt,dt]``
    (dt = fcc.frame_s).
    """
    o, m, dt = sc.oracles, sc.monitor, sc.fcc.frame_s
    confirm_s = (m.confirm_frames - 1) * dt
    # The oracle counts a bounce when the gears have been off the ground bounce_min_airborne_s since
    # the last state on it: that many airborne samples (at least one).
    airborne_frames = max(1, math.ceil(o.bounce_min_airborne_s / dt - 1e-9))
    return [
        {"name": "no_monitor_trip",
         "formula": f"always not (historically[0,{_num(confirm_s)}] (d_deg > {_num(m.threshold_deg)}))",
         "description": "monitor_trip: d above monitor.threshold_deg for monitor.confirm_frames frames in a row."},
        {"name": "no_hard_landing",
         "formula": f"always (((main_wow > 0.5) and once[{_num(dt)},{_num(dt)}] (main_wow < 0.5)) -> "
                    f"once[{_num(dt)},{_num(dt)}] (hdot_fps > {_num(-o.hard_landing_fps)}))",
         "description": "hard_landing: at every main-gear contact, the sink rate of the frame before it below "
                        "oracles.hard_landing_fps."},
        {"name": "no_tail_strike",
         "formula": f"always ((main_wow > 0.5) -> (theta_deg < {_num(o.tail_strike_pitch_deg)}))",
         "description": "tail_strike: on the main gears, the pitch below oracles.tail_strike_pitch_deg."},
        {"name": "no_bounce",
         "formula": f"always not ((historically[0,{_num((airborne_frames - 1) * dt)}] (main_wow < 0.5)) and "
                    f"(once (main_wow > 0.5)))",
         "description": "bounce: after a main-gear contact, never off the ground for "
                        "oracles.bounce_min_airborne_s."},
        {"name": "no_loss_of_control",
         "formula": f"always ((main_wow < 0.5) -> ((theta_deg > {_num(o.pitch_min_deg)}) and "
                    f"(theta_deg < {_num(o.pitch_max_deg)}) and (nz_g > {_num(o.nz_min_g)}) and "
                    f"(nz_g < {_num(o.nz_max_g)}) and (alpha_deg < {_num(o.alpha_max_deg)})))",
         "description": "loss_of_control: airborne, pitch, load factor and angle of attack inside their "
                        "envelope."},
    ]


_REQUIREMENTS_DOC = """\
Requirements in Signal Temporal Logic (docs/requirements.md), none by default. Each [[requirements]]
table is one: a name (lower-case letters, digits and '_', starting with a letter, unique, at most 40
characters: it names the episodes.csv columns req_<name>_rho, the robustness, and req_<name>_s, the
time it was falsified), a formula over the episode columns (units in the names: the columns of
ast_toolkit/contract.py COLUMNS) and a description. Operators: always, eventually, historically,
once, until, since, not, and, or, ->; intervals [a,b] in seconds of simulated time. A requirement
whose robustness is negative is falsified: a failure in the episodes table, the traces and the
report; campaign.objective = "robustness" makes minus the robustness the fitness.

The formulas see one sample per frame and a last sample: the state after the last frame, where the
oracles look last. Past the end of an episode there is nothing: a bounded eventually that runs past
it holds only if it holds before the end (an episode cut short by a trip falsifies it), a window
wholly past the end makes eventually false and always true.

The built-in oracles, written as requirements with this file's limits (they give the same verdicts;
uncomment one to have its robustness, as a column and as a fitness):"""


def _requirements_lines(sc: Scenario) -> list[str]:
    lines = ["", _RULE] + _comment(_REQUIREMENTS_DOC)
    for req in oracle_requirements(sc):
        lines += [""] + ["# " + line for line in tomli_w.dumps({"requirements": [req]}).splitlines()]
    return lines
