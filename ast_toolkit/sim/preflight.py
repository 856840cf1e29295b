"""Pre-flight checks of a scenario: the CLI runs them before anything flies.

* :func:`check_nominal_trim`: the nominal (undispersed) start trims; when it does not, the error
  names the scenario keys that set the start and, when the speed is too low, the lowest speed that
  trims (the trim envelope is on the documentation's model page, ``docs/model.md``);
* :func:`approach_time_warning`: the nominal approach can touch down and roll out within
  ``episode.max_time_s``;
* :func:`check_lanes`: each lane's law resets and computes a first frame (an FMU whose
  initialisation or ``doStep`` fails is named before any campaign starts).
"""

from __future__ import annotations

import math

from ast_toolkit.lanelaw import LaneFault, LawError
from ast_toolkit.lanes import lane_laws
from ast_toolkit.scenario import Scenario
from ast_toolkit.sim.aircraft import TrimError, trim_approach

#: Knots to feet per second (1 kt = 1852 m per hour, 1 ft = 0.3048 m).
KT2FPS = 1852.0 / 3600.0 / 0.3048


def check_nominal_trim(scenario: Scenario) -> None:
    """Trim the scenario's nominal (undispersed) start.

    Raises:
        TrimError: it cannot be trimmed; the message names the scenario keys that set the start
            and, when the speed is too low, the lowest speed that trims with this fuel.
    """
    ac = scenario.aircraft
    try:
        trim_approach(ac, ac.h_agl_ft, ac.vc_kts, -ac.glide_path_deg)
        return
    except TrimError as err:
        failure = str(err)
    keys = (f"aircraft.vc_kts = {ac.vc_kts:g}, aircraft.glide_path_deg = {ac.glide_path_deg:g}, "
            f"aircraft.fuel_per_tank_lbs = {ac.fuel_per_tank_lbs:g}, aircraft.h_agl_ft = {ac.h_agl_ft:g}")
    lowest = _lowest_trimmable_vc_kts(scenario)
    if lowest is not None and lowest > ac.vc_kts:
        hint = (f"the lowest speed that trims with this fuel and glide path is about {lowest:.0f} kt: raise "
                "aircraft.vc_kts or lower aircraft.fuel_per_tank_lbs")
    else:
        hint = "see the trim envelope in docs/model.md (Aircraft and trim)"
    raise TrimError(f"the nominal approach cannot be trimmed with {keys}; {hint} ({failure})")


def check_lanes(scenario: Scenario) -> None:
    """Reset a new lane of each law and step it once on a level-flight sample (no set-point, no
    pitch rate, 1000 ft, no strut compression).

    Raises:
        LawError: a lane's law fails to reset or to step, or its first order is not a finite
            number; the message names the lane and the law's own message.
    """
    for name, law in lane_laws(scenario).items():
        lane = law.create()
        try:
            lane.reset(0.0)
            order = lane.step(0.0, 0.0, 1000.0, 0.0)
        except LaneFault as err:
            raise LawError(f"the {name.upper()} lane's law ({law.identity.describe()}) fails its first frame: "
                           f"{err}") from None
        finally:
            close = getattr(lane, "close", None)
            if callable(close):
                close()
        if not math.isfinite(order):
            raise LawError(f"the {name.upper()} lane's law ({law.identity.describe()}) gives the order {order!r} deg "
                           "on its first frame: an order is a finite number")


def _lowest_trimmable_vc_kts(scenario: Scenario, tol_kts: float = 0.25) -> float | None:
    """The lowest airspeed (kt) that trims the scenario's start, by bisection up to the schema's
    maximum (None if that does not trim either)."""
    ac = scenario.aircraft
    hi = min(float(m.le) for m in type(ac).model_fields["vc_kts"].metadata if getattr(m, "le", None) is not None)

    def trims(vc_kts: float) -> bool:
        try:
            trim_approach(ac, ac.h_agl_ft, vc_kts, -ac.glide_path_deg)
        except TrimError:
            return False
        return True

    lo = ac.vc_kts
    if lo >= hi or not trims(hi):
        return None
    while hi - lo > tol_kts:
        mid = 0.5 * (lo + hi)
        if trims(mid):
            hi = mid
        else:
            lo = mid
    return hi


def approach_time_s(scenario: Scenario) -> float:
    """Estimated time from the start to touchdown on the glide path, s: height over the sink rate
    ``vc sin(glide path)`` (airspeed taken as true airspeed, calm air)."""
    ac = scenario.aircraft
    return ac.h_agl_ft / (ac.vc_kts * KT2FPS * math.sin(math.radians(ac.glide_path_deg)))


def approach_time_warning(scenario: Scenario) -> str | None:
    """A warning when the nominal approach cannot touch down and roll out within
    ``episode.max_time_s`` (every episode would end on the time limit), else None."""
    need_s = approach_time_s(scenario)
    ep = scenario.episode
    if need_s + ep.rollout_s <= ep.max_time_s:
        return None
    ac = scenario.aircraft
    return (f"the nominal approach needs about {need_s:.0f} s to touch down (aircraft.h_agl_ft = {ac.h_agl_ft:g} "
            f"at aircraft.vc_kts = {ac.vc_kts:g} on aircraft.glide_path_deg = {ac.glide_path_deg:g}) plus "
            f"episode.rollout_s = {ep.rollout_s:g} s of roll-out, more than episode.max_time_s = "
            f"{ep.max_time_s:g} s: episodes will end on the time limit before the landing completes")
