"""The aircraft model JSBSim flies: the package's own A320 with landing hardware it lacks.

JSBSim's shipped A320 has no ground spoilers and its main struts rebound with the same damping they
compress with, so in landing configuration (where lift is about the weight at touchdown) every
touchdown, even at 2 ft/s, hops off the runway again: a bounce on every nominal landing. A real
A320 lands on oleo struts whose rebound is damped several times harder than their compression, and
dumps its lift with ground spoilers at touchdown. This module derives, at run time and from the
installed package's file (nothing of JSBSim's is copied into this project), a model with:

* ``damping_coeff_rebound`` = ``REBOUND_DAMPING_FACTOR`` x the compression damping on the main gears;
* a ground-spoiler channel: ``fcs/ground-spoiler-cmd-norm`` -> ``fcs/ground-spoiler-pos-norm``, full
  travel in ``GROUND_SPOILER_TRAVEL_S``, lift coefficient ``GROUND_SPOILER_DCL`` and drag
  coefficient ``GROUND_SPOILER_DCD`` at full travel. The simulation core commands it once the main
  gears have been on the ground ``aircraft.ground_spoiler_delay_s`` without a break.

The derived file is written once per process into a private temporary directory (removed at exit),
beside links to the package's engine and systems folders; JSBSim itself writes nothing.
"""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

import jsbsim

REBOUND_DAMPING_FACTOR = 2.0
GROUND_SPOILER_TRAVEL_S = 1.0
GROUND_SPOILER_DCL = -0.9
GROUND_SPOILER_DCD = 0.10

GROUND_SPOILER_CMD = "fcs/ground-spoiler-cmd-norm"
GROUND_SPOILER_POS = "fcs/ground-spoiler-pos-norm"

_ROOT: dict[str, Path] = {}


def _sub(parent: ET.Element, tag: str, text: str | None = None, **attrib: str) -> ET.Element:
    el = ET.SubElement(parent, tag, attrib)
    if text is not None:
        el.text = text
    return el


def _coefficient(axis: ET.Element, name: str, description: str, value: float) -> None:
    fn = _sub(axis, "function", name=name)
    _sub(fn, "description", description)
    prod = _sub(fn, "product")
    for prop in ("aero/qbar-psf", "metrics/Sw-sqft", GROUND_SPOILER_POS):
        _sub(prod, "property", prop)
    _sub(prod, "value", repr(value))


def derive(source: Path) -> ET.ElementTree:
    """The shipped aircraft file at ``source`` with the landing hardware added."""
    tree = ET.parse(source)
    root = tree.getroot()
    for contact in root.iter("contact"):
        name = contact.get("name", "")
        if contact.get("type") == "BOGEY" and "MLG" in name:
            damping = contact.find("damping_coeff")
            if damping is None or damping.text is None:
                raise RuntimeError(f"{source}: main gear {name} has no damping_coeff")
            rebound = ET.Element("damping_coeff_rebound", {"unit": damping.get("unit", "LBS/FT/SEC")})
            rebound.text = repr(float(damping.text) * REBOUND_DAMPING_FACTOR)
            contact.insert(list(contact).index(damping) + 1, rebound)
    fcs = root.find("flight_control")
    if fcs is None:
        raise RuntimeError(f"{source}: no flight_control section")
    declare = ET.Element("property", {"value": "0"})
    declare.text = GROUND_SPOILER_CMD
    fcs.insert(0, declare)
    channel = _sub(fcs, "channel", name="Ground spoilers")
    kin = _sub(channel, "kinematic", name="Ground spoiler actuator")
    _sub(kin, "input", GROUND_SPOILER_CMD)
    trav = _sub(kin, "traverse")
    for pos, t in (("0", "0"), ("1", repr(GROUND_SPOILER_TRAVEL_S))):
        setting = _sub(trav, "setting")
        _sub(setting, "position", pos)
        _sub(setting, "time", t)
    _sub(kin, "output", GROUND_SPOILER_POS)
    axes = {ax.get("name"): ax for ax in root.iter("axis")}
    _coefficient(axes["LIFT"], "aero/coefficient/CLgroundspoiler", "Lift_dump_by_ground_spoilers", GROUND_SPOILER_DCL)
    _coefficient(axes["DRAG"], "aero/coefficient/CDgroundspoiler", "Drag_of_ground_spoilers", GROUND_SPOILER_DCD)
    return tree


def model_root(model: str) -> Path:
    """A JSBSim root directory holding the derived ``model`` (made once per process)."""
    if model in _ROOT:
        return _ROOT[model]
    package_root = Path(jsbsim.get_default_root_dir())
    source = package_root / "aircraft" / model / f"{model}.xml"
    root = Path(tempfile.mkdtemp(prefix="ast_toolkit_jsbsim_"))
    atexit.register(shutil.rmtree, root, True)
    for folder in ("engine", "systems"):
        if (package_root / folder).is_dir():
            os.symlink(package_root / folder, root / folder)
    (root / "aircraft" / model).mkdir(parents=True)
    derive(source).write(root / "aircraft" / model / f"{model}.xml", encoding="utf-8", xml_declaration=True)
    _ROOT[model] = root
    return root
