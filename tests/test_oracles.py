"""The oracles are pure: a state in, the evidence out (None: not fired), the aircraft untouched."""

import math

import pytest

from ast_toolkit.contract import AIRCRAFT_COLUMNS
from ast_toolkit.scenario import OraclesConfig
from ast_toolkit.sim.core import AircraftState, hard_landing, loss_of_control, state_fault, tail_strike

LIMITS = OraclesConfig()
# On the glide path, airborne, every value inside its envelope.
CALM = AircraftState(t_s=1.0, h_agl_ft=50.0, ra_ft=45.0, hdot_fps=-10.0, vc_kts=135.0, theta_deg=2.0, q_dps=0.0,
                     alpha_deg=5.0, nz_g=1.0, main_wow=0.0, nose_wow=0.0, dist_ft=1000.0, elevator_deg=-2.0,
                     throttle=0.4)


def test_the_state_has_the_episodes_aircraft_columns_in_order():
    assert AircraftState._fields == AIRCRAFT_COLUMNS
    assert CALM.h_agl_ft == CALM[AIRCRAFT_COLUMNS.index("h_agl_ft")]


def test_a_calm_approach_fires_nothing():
    assert state_fault(CALM) is None
    assert tail_strike(CALM, LIMITS) is None
    assert loss_of_control(CALM, LIMITS) is None
    assert hard_landing(LIMITS.hard_landing_fps, LIMITS) is None  # the limit itself is not hard


@pytest.mark.parametrize(("change", "reason"), [
    ({"nz_g": math.nan}, "nonfinite_state"),
    ({"h_agl_ft": math.inf}, "nonfinite_state"),
    ({"h_agl_ft": -20.5}, "divergence"),
    ({"theta_deg": -90.5}, "divergence"),
])
def test_a_state_the_simulation_cannot_stand_for_is_a_fault(change, reason):
    assert state_fault(CALM._replace(**change)) == reason


def test_the_envelope_oracles_name_the_value_and_its_limit():
    assert hard_landing(12.0, LIMITS) == {"sink_fps": 12.0, "limit_fps": LIMITS.hard_landing_fps}
    on_ground = CALM._replace(main_wow=1.0, theta_deg=LIMITS.tail_strike_pitch_deg + 0.5)
    assert tail_strike(on_ground, LIMITS) == {"theta_deg": on_ground.theta_deg,
                                              "limit_deg": LIMITS.tail_strike_pitch_deg}
    assert tail_strike(on_ground._replace(main_wow=0.0), LIMITS) is None  # airborne: no tail strike
    stall = CALM._replace(alpha_deg=LIMITS.alpha_max_deg + 1.0)
    assert loss_of_control(stall, LIMITS) == {"alpha_deg": stall.alpha_deg, "limit_deg": LIMITS.alpha_max_deg}
    assert loss_of_control(stall._replace(main_wow=1.0), LIMITS) is None  # on the ground: never
    # The pitch is checked before the load factor, the load factor before the angle of attack.
    worst = stall._replace(theta_deg=LIMITS.pitch_max_deg + 1.0, nz_g=LIMITS.nz_max_g + 1.0)
    assert set(loss_of_control(worst, LIMITS)) == {"theta_deg", "limits_deg"}
    assert set(loss_of_control(worst._replace(theta_deg=0.0), LIMITS)) == {"nz_g", "limits_g"}
