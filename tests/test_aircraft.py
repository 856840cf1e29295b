import os
import subprocess
import sys

import numpy as np

from ast_toolkit import constants as P
from ast_toolkit.policy import NOMINAL
from ast_toolkit.sim.aircraft import TRIM_TOL_ACCEL_FPS2, TRIM_TOL_QDOT_RAD_S2, Aircraft
from ast_toolkit.sim.attacks import Noise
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
    ac._initialize(trim.h_agl_ft, trim.vc_kts, trim.gamma_deg, trim.alpha_deg, trim.elevator_deg, trim.throttle)
    reused = fly()
    ac.reset(trim)
    recreated = fly()
    assert not np.array_equal(first, reused)
    assert np.array_equal(first, recreated)


_FRESH = """
import hashlib, sys
from ast_toolkit.scenario import load_scenario
from ast_toolkit.sim.attacks import Noise
from ast_toolkit.sim.core import rollout
ep = rollout(Noise(), load_scenario(sys.argv[1]), 7)
sys.stdout.write(hashlib.sha256(ep.data.tobytes()).hexdigest())
"""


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
