import os
import subprocess
import sys

import numpy as np
import pytest

from ast_toolkit.policies import NOMINAL
from ast_toolkit.policies.attacks import Noise
from ast_toolkit.sim import aircraft as aircraft_module
from ast_toolkit.sim import properties as P
from ast_toolkit.sim.aircraft import (
    TRIM_CACHE_SIZE,
    TRIM_TOL_ACCEL_FPS2,
    TRIM_TOL_QDOT_RAD_S2,
    Aircraft,
    TrimError,
    initialize,
    trim_approach,
)
from ast_toolkit.sim.core import rollout


def test_trim_zeroes_body_accelerations_on_the_glide_path(scenario):
    ac = Aircraft(scenario.aircraft)
    trim = ac.trim(1000.0, scenario.aircraft.vc_kts, -3.0)
    udot, wdot, qdot = trim.residual
    assert abs(udot) < TRIM_TOL_ACCEL_FPS2 and abs(wdot) < TRIM_TOL_ACCEL_FPS2  # ft/s^2
    assert abs(qdot) < TRIM_TOL_QDOT_RAD_S2  # rad/s^2
    assert 0.0 < trim.throttle < 1.0
    ac.reset(trim)
    assert ac.fdm[P.FCS_FLAP_POS_DEG] == 40.0
    assert abs(ac.fdm[P.GAMMA_DEG] + 3.0) < 1e-6
    # Held controls: the trimmed aircraft stays on its path for 2 s.
    theta0, vc0 = ac.fdm[P.THETA_DEG], ac.fdm[P.VC_KTS]
    for _ in range(2 * scenario.aircraft.integration_hz):
        ac.fdm.run()
    assert abs(ac.fdm[P.THETA_DEG] - theta0) < 0.05
    assert abs(ac.fdm[P.VC_KTS] - vc0) < 0.2
    assert abs(ac.fdm[P.GAMMA_DEG] + 3.0) < 0.05


def test_a_reused_executive_drifts_so_reset_recreates_it(scenario):
    # Why Aircraft.reset re-creates the executive: a second run_ic() on a used one does not
    # give the first trajectory back.
    ac = Aircraft(scenario.aircraft)
    trim = ac.trim(1000.0, scenario.aircraft.vc_kts, -3.0)

    def fly():
        out = []
        for _ in range(2000):
            ac.fdm.run()
            out.append(ac.fdm[P.THETA_DEG])
        return np.array(out)

    ac.reset(trim)
    first = fly()
    initialize(ac.fdm, ac, trim.h_agl_ft, trim.vc_kts, trim.gamma_deg, trim.alpha_deg, trim.elevator_deg,
               trim.throttle)
    reused = fly()
    ac.reset(trim)
    recreated = fly()
    assert not np.array_equal(first, reused)
    assert np.array_equal(first, recreated)


_FRESH = """
import hashlib, sys
from ast_toolkit.scenario import load_scenario
from ast_toolkit.policies.attacks import Noise
from ast_toolkit.sim.core import rollout
ep = rollout(Noise(), load_scenario(sys.argv[1]), 7)
sys.stdout.write(hashlib.sha256(ep.data.tobytes()).hexdigest())
"""


@pytest.mark.slow
def test_episode_k_in_a_worker_equals_the_same_episode_in_a_fresh_process(scenario, tmp_path):
    import hashlib

    from .conftest import DEFAULT_SCENARIO

    rollout(NOMINAL, scenario, 3)
    rollout(Noise(), scenario, 5)
    here = hashlib.sha256(rollout(Noise(), scenario, 7).data.tobytes()).hexdigest()
    env = {**os.environ, "JSBSIM_DEBUG": ""}  # the toolkit must silence JSBSim by itself
    env.pop("JSBSIM_DEBUG")
    done = subprocess.run(
        [sys.executable, "-c", _FRESH, str(DEFAULT_SCENARIO)], capture_output=True, text=True,
        cwd=tmp_path, env=env, check=True,
    )
    assert done.stdout == here
    assert done.stderr == ""  # JSBSim printed nothing
    assert list(tmp_path.iterdir()) == []  # and wrote no file


def test_halving_the_integration_step_changes_touchdown_by_less_than_5_percent(scenario, nominal):
    fine = rollout(NOMINAL, scenario.with_updates({"aircraft.integration_hz": 2 * scenario.aircraft.integration_hz}), 0)
    for key in ("sink_fps", "theta_deg"):
        a, b = nominal.touchdown[key], fine.touchdown[key]
        assert abs(a - b) <= 0.05 * abs(b), (key, a, b)
    assert nominal.bounces == fine.bounces == 0


# The default trim, as committed before trims were solved on their own executive:
# solving on a fresh executive gives these bits.
DEFAULT_TRIM = (3.878819941539658, -13.51706863135041, 0.44819579280711125)


def test_a_trim_does_not_depend_on_what_the_aircraft_flew_before(scenario):
    # The solve used to run on the aircraft's own executive, left as the last episode ended it.
    ac = Aircraft(scenario.aircraft)
    condition = (scenario.aircraft.h_agl_ft, scenario.aircraft.vc_kts, -scenario.aircraft.glide_path_deg)
    aircraft_module._TRIMS.clear()
    first = ac.trim(*condition)
    assert (first.alpha_deg, first.elevator_deg, first.throttle) == DEFAULT_TRIM
    ac.reset(first)
    for _ in range(3000):
        ac.fdm.run()
    ac.fdm[P.FCS_ELEVATOR_CMD_NORM] = 0.7
    for _ in range(500):
        ac.fdm.run()
    aircraft_module._TRIMS.clear()
    again = ac.trim(*condition)
    assert again == first
    # Dispersed conditions too: the same bits after the aircraft has flown.
    a = trim_approach(scenario.aircraft, 1033.7, 151.2, -3.0)
    aircraft_module._TRIMS.clear()
    assert Aircraft(scenario.aircraft).trim(1033.7, 151.2, -3.0) == a


def test_the_trim_cache_is_bounded(scenario):
    aircraft_module._TRIMS.clear()
    for i in range(TRIM_CACHE_SIZE + 3):
        aircraft_module._TRIMS[(scenario.aircraft, 1000.0 + i, 155.0, -3.0)] = None  # fill cheaply
    trim_approach(scenario.aircraft, 999.0, 155.0, -3.0)  # one real solve pushes out the oldest
    assert aircraft_module.trim_cache_size() == TRIM_CACHE_SIZE
    assert (scenario.aircraft, 999.0, 155.0, -3.0) in aircraft_module._TRIMS
    aircraft_module._TRIMS.clear()


def test_too_slow_an_approach_does_not_trim_and_the_envelope_edge_does(scenario):
    # The trimmable envelope of the README: at the default fuel (2000 lb per tank) the lowest
    # speed that trims is about 133 kt on any glide path of the schema's range.
    for glide_path_deg in (2.0, 4.5):
        with pytest.raises(TrimError, match="130 kt"):
            trim_approach(scenario.aircraft, 1000.0, 130.0, -glide_path_deg)
        assert trim_approach(scenario.aircraft, 1000.0, 134.0, -glide_path_deg).elevator_deg < 0.0
    heavy = scenario.aircraft.model_copy(update={"fuel_per_tank_lbs": 10000.0})
    with pytest.raises(TrimError, match="10000 lb"):
        trim_approach(heavy, 1000.0, 140.0, -3.0)
    trim_approach(heavy, 1000.0, 147.0, -3.0)


# -- scenarios that cannot trim -----------------------------------------------

def test_a_dispersed_start_that_cannot_trim_is_an_invalid_episode_not_an_exception(scenario):
    # 134 kt trims; seed 8 draws 125.3 kt, below the envelope: that episode is invalid, no frame.
    sc = scenario.with_updates({"aircraft.vc_kts": 134.0, "dispersion.vc_sd_kts": 5.0, "episode.max_time_s": 2.0})
    ep = rollout(NOMINAL, sc, 8)
    assert not ep.valid and ep.end_reason == "sim_fault" and ep.frames == 0 and ep.duration_s == 0.0
    assert ep.invalid_reason == "untrimmable" and ep.invalid_frame == 0
    assert ep.oracles["sim_fault"].evidence["vc_kts"] < 126.0 and ep.failures == []
    assert "cannot trim A320" in ep.oracles["sim_fault"].evidence["message"]
    assert rollout(NOMINAL, sc, 6).valid  # 139.3 kt


def _cli(tmp_path, command: str, toml: str, *args: str):
    from typer.testing import CliRunner

    from ast_toolkit.cli import app

    path = tmp_path / "s.toml"
    path.write_text(toml)
    return CliRunner().invoke(app, [command, str(path), *args])


def test_simulate_and_run_refuse_a_nominal_start_that_cannot_trim_in_one_line(tmp_path):
    toml = "[aircraft]\nvc_kts = 130.0\nglide_path_deg = 4.5\n"
    for command, args in (("simulate", ()), ("run", ("--out", str(tmp_path / "run")))):
        result = _cli(tmp_path, command, toml, *args)
        assert result.exit_code == 2, result.output
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in result.output
        for key in ("aircraft.vc_kts = 130", "aircraft.glide_path_deg = 4.5", "aircraft.fuel_per_tank_lbs = 2000",
                    "about 133 kt"):
            assert key in lines[0], lines[0]
    assert not (tmp_path / "run").exists()  # nothing flew, nothing was written


def test_simulate_warns_when_the_approach_cannot_land_within_the_time_limit(tmp_path):
    toml = "[aircraft]\nh_agl_ft = 1500.0\nvc_kts = 140.0\nglide_path_deg = 3.5\n[episode]\nmax_time_s = 20.0\n"
    result = _cli(tmp_path, "simulate", toml)
    assert result.exit_code == 0, result.output
    assert "warning:" in result.stderr and "about 104 s to touch down" in result.stderr
    assert "episode.max_time_s = 20 s" in result.stderr
    assert "time_limit" in result.stdout
    ok = _cli(tmp_path, "simulate", "[episode]\nmax_time_s = 20.0\n[aircraft]\nh_agl_ft = 200.0\n")
    assert ok.exit_code == 0 and "warning" not in ok.stderr  # 200 ft: about 15 s, plus 5 s of roll-out
