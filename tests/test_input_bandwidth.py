"""adversary.input_bandwidth_hz: a first-order low-pass on the adversary's input, against the real JSBSim."""

import math

import numpy as np
import pytest

from ast_toolkit.policies.attacks import Constant, Noise
from ast_toolkit.scenario import ScenarioError, load_scenario
from ast_toolkit.sim.core import LandingSim, rollout

from .conftest import ROOT


def _fly(sc, policy, frames: int, seed: int = 0):
    sim = LandingSim(sc)
    obs = sim.reset(seed)
    policy.reset(np.random.default_rng([seed, 1]))
    for _ in range(frames):
        obs, *_ = sim.step(policy.act(obs))
    return sim.episode()


def test_the_step_response_is_the_zero_order_hold_discretisation(scenario):
    sc = scenario.with_updates({"adversary.input_bandwidth_hz": 2.0})
    ep = _fly(sc, Constant(u=0.5, delay=1.0, start_s=0.5), 300)
    a = math.exp(-2.0 * math.pi * 2.0 * sc.fcc.frame_s)
    k = np.arange(300)
    step = 0.5 * sc.adversary.u_max_dps
    expected = np.where(k < 50, 0.0, step * (1.0 - a ** (k - 49.0)))
    assert np.max(np.abs(ep["u_adv_dps"] - expected)) < 1e-12
    # The policy's action is recorded as it was; the filtered input is what joins the set-point
    # (the command sampled at t_k is the knot decided in frame k-1).
    assert np.all(ep["action_u"] == np.where(k < 50, 0.0, 0.5))
    assert np.array_equal(ep["u_cmd_dps"][1:], ep["u_op_dps"][:-1] + ep["u_adv_dps"][:-1])
    # 2 Hz at 10 ms: a = 0.8819, so 11 frames into the step the input has 75 % of it.
    assert 0.74 * step < ep["u_adv_dps"][60] < 0.76 * step


def test_the_filter_state_starts_at_zero_every_episode(scenario):
    sc = scenario.with_updates({"adversary.input_bandwidth_hz": 1.0})
    sim = LandingSim(sc)
    for _ in range(2):
        obs = sim.reset(0)
        for _ in range(40):
            obs, *_ = sim.step(np.array([1.0, -1.0]))
        u = sim.episode()["u_adv_dps"]
        a = math.exp(-2.0 * math.pi * sc.fcc.frame_s)
        assert u[0] == pytest.approx(sc.adversary.u_max_dps * (1.0 - a), abs=1e-12)


def test_off_flies_the_episodes_of_today_bit_for_bit(scenario):
    noise = Noise(amplitude=1.0, delay=1.0)
    today = rollout(noise, scenario, 3)
    zero = rollout(noise, scenario.with_updates({"adversary.input_bandwidth_hz": 0.0}), 3)
    assert scenario.adversary.input_bandwidth_hz is None
    assert np.array_equal(today.data, zero.data) and today.events == zero.events
    assert np.array_equal(today["u_adv_dps"], today["action_u"] * scenario.adversary.u_max_dps)
    filtered = rollout(noise, scenario.with_updates({"adversary.input_bandwidth_hz": 2.0}), 3)
    assert np.array_equal(filtered["action_u"][:100], today["action_u"][:100])  # the same policy output
    assert np.std(np.diff(filtered["u_adv_dps"][:100])) < 0.2 * np.std(np.diff(today["u_adv_dps"][:100]))


@pytest.mark.parametrize(("text", "line"), [
    ("[adversary]\ninput_bandwidth_hz = -1.0\n",
     "key 'adversary.input_bandwidth_hz': value -1.0: must be a number between 0.0 and 100.0"),
    ("[adversary]\ninput_bandwidth_hz = '2'\n",
     "key 'adversary.input_bandwidth_hz': value '2': must be a number between 0.0 and 100.0"),
    ("[adversary]\ninput_bandwidth_hz = 60.0\n",
     "keys 'adversary.input_bandwidth_hz' (60.0) and 'fcc.frame_s' (0.01): adversary.input_bandwidth_hz must "
     "be below the Nyquist frequency 0.5 / fcc.frame_s"),
])
def test_a_bad_bandwidth_is_a_one_line_scenario_error(tmp_path, text, line):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    assert str(err.value).splitlines() == [f"{path}: {line}"]


def test_the_pilot_scenario_filters_at_2_hz_for_the_trip():
    sc = load_scenario(ROOT / "scenarios" / "a320_landing_pilot.toml")
    assert sc.adversary.input_bandwidth_hz == 2.0 and sc.campaign.objective == "trip"
