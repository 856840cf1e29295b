import numpy as np
import pytest

from ast_toolkit.scenario import LaneParams, MonitorConfig
from ast_toolkit.sim.attacks import Noise
from ast_toolkit.sim.core import rollout
from ast_toolkit.sim.fcc import Lane, Mode, Monitor


def test_identical_lanes_without_delay_give_bit_identical_orders(scenario):
    ep = rollout(Noise(delay=-1.0), scenario, 11)
    assert ep.frames > 1000
    assert np.array_equal(ep["com_order_deg"], ep["mon_order_deg"])
    assert np.array_equal(ep["com_integrator_deg"], ep["mon_integrator_deg"])
    assert ep.max_d_deg == 0.0


def test_mon_samples_the_command_delay_after_com(scenario):
    ep = rollout(Noise(), scenario, 2)
    frac = ep["delay_s"] / scenario.fcc.frame_s
    u_prev = ep["com_u_dps"]
    u_next = np.append(u_prev[1:], np.nan)
    expect = u_prev + frac * (u_next - u_prev)
    np.testing.assert_allclose(ep["mon_u_dps"][:-1], expect[:-1], rtol=0, atol=1e-12)
    assert 0.0 <= ep["delay_s"].min() and ep["delay_s"].max() <= scenario.fcc.max_delay_s


def test_sensors_are_interpolated_between_integration_steps(scenario):
    # MON never acts on the aircraft, so runs that differ only in the delay fly the same
    # trajectory. A delay of half an integration step must then read halfway between COM's sample
    # (step 0 of the frame) and the one-step-delay sample (step 1): linear interpolation.
    from ast_toolkit.sim.attacks import Sine

    step_s = 1.0 / scenario.aircraft.integration_hz

    def fly(delay_s):
        action = 2.0 * delay_s / scenario.fcc.max_delay_s - 1.0
        return rollout(Sine(amplitude=1.0, freq_hz=2.0, delay=action), scenario, 0)

    one, half = fly(step_s), fly(0.5 * step_s)
    assert np.array_equal(one["q_dps"], half["q_dps"])
    expect = 0.5 * (half["com_q_dps"] + one["mon_q_dps"])
    np.testing.assert_allclose(half["mon_q_dps"], expect, rtol=0, atol=1e-12)
    assert np.abs(one["mon_q_dps"] - one["com_q_dps"]).max() > 1e-3  # the step is felt


def _lane(**kw) -> Lane:
    return Lane(LaneParams(**kw), 0.01)


def test_integrator_is_frozen_when_the_order_saturates_the_same_way():
    lane = _lane(order_min_deg=-5.0)
    lane.reset(-4.0)
    for _ in range(200):
        lane.step(3.0, 0.0, 500.0, 0.0)  # large nose-up demand, no response
    assert lane.order_deg == -5.0
    frozen = lane.integrator_deg
    lane.step(3.0, 0.0, 500.0, 0.0)
    assert lane.integrator_deg == frozen


def test_modes_follow_radio_altitude_and_debounced_weight_on_wheels():
    lane = _lane(ground_debounce_frames=3, air_debounce_frames=2)
    lane.reset(-10.0)
    lane.step(0, 0, 60.0, 0.0)
    assert lane.mode == Mode.FLIGHT
    lane.step(0, 0, 40.0, 0.0)
    assert lane.mode == Mode.FLARE
    for expected in (Mode.FLARE, Mode.FLARE, Mode.GROUND):
        lane.step(0, 0, 0.0, 0.2)
        assert lane.mode == expected
    lane.step(0, 0, 0.5, 0.0)
    assert lane.mode == Mode.GROUND
    lane.step(0, 0, 0.5, 0.0)
    assert lane.mode == Mode.FLARE


@pytest.mark.parametrize("n", [1, 3])
def test_monitor_trips_after_n_consecutive_frames_and_latches(n):
    m = Monitor(MonitorConfig(threshold_deg=2.0, confirm_frames=n))
    seq = [3.0] * (n - 1) + [1.0] + [3.0] * n + [0.0, 0.0]
    trips = [m.update(d, k) for k, d in enumerate(seq)]
    assert trips.count(True) == 1
    assert trips.index(True) == 2 * n - 1
    assert m.tripped and m.trip_frame == 2 * n - 1
