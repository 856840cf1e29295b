import numpy as np
import pytest

from ast_toolkit.contract import Mode
from ast_toolkit.lanes import Lane, Monitor
from ast_toolkit.policies.attacks import Noise
from ast_toolkit.scenario import LaneParams, MonitorConfig
from ast_toolkit.sim.core import rollout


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
    from ast_toolkit.policies.attacks import Sine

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


# -- every frame is `substeps` integration steps ---------------------------------

def _sim_time_after_one_frame(scenario, delay_s: float) -> float:
    from ast_toolkit.sim.core import LandingSim

    sim = LandingSim(scenario)
    sim.reset(0)
    t0 = sim.aircraft.fdm["simulation/sim-time-sec"]
    action_delay = 2.0 * delay_s / scenario.fcc.max_delay_s - 1.0
    sim.step(np.array([0.0, action_delay]))
    assert sim.episode()["delay_s"][0] == pytest.approx(delay_s, rel=1e-3, abs=1e-16)
    return sim.aircraft.fdm["simulation/sim-time-sec"] - t0


@pytest.mark.parametrize("delay_s", [1e-13, 0.0, 0.5e-3, 2.5e-3, 5e-3])
def test_a_frame_integrates_substeps_steps_whatever_the_delay(scenario, delay_s):
    # A delay a rounding error above 0 (a saturated tanh gives one) used to integrate 11 steps.
    steps = _sim_time_after_one_frame(scenario, delay_s) * scenario.aircraft.integration_hz
    assert round(steps, 6) == scenario.substeps == 10


# -- the flare bias through GROUND -> FLARE --------------------------------------

def test_the_flare_bias_is_continuous_when_a_bounce_brings_the_lane_back_to_flare():
    lane = _lane(ground_debounce_frames=3, air_debounce_frames=2, flare_bias_deg=2.0, flare_bias_ramp_s=1.0)
    lane.reset(-10.0)
    ramp_step = 2.0 * 0.01 / 1.0
    for _ in range(150):  # FLARE for 1.5 s: the bias reaches its full 2 deg
        lane.step(0, 0, 10.0, 0.0)
    assert lane.mode == Mode.FLARE and lane.bias_deg == 2.0
    for _ in range(30):  # on the ground: GROUND after 3 frames, the bias washes out
        lane.step(0, 0, 0.0, 0.2)
    assert lane.mode == Mode.GROUND
    washed = lane.bias_deg
    assert 0.0 < washed < 0.5
    lane.step(0, 0, 0.5, 0.0)
    assert lane.mode == Mode.GROUND
    lane.step(0, 0, 0.5, 0.0)  # back in FLARE after the air debounce
    assert lane.mode == Mode.FLARE
    before = washed * lane._washout  # the last GROUND frame washed it once more
    # The ramp resumes from the washed-out bias (one ramp step up), not from the touchdown's 2 deg.
    assert lane.bias_deg == pytest.approx(before + ramp_step, abs=1e-12)
    for _ in range(10):
        previous = lane.bias_deg
        lane.step(0, 0, 0.5, 0.0)
        assert lane.bias_deg - previous == pytest.approx(ramp_step, abs=1e-12)


# -- signals of time follow the scenario's frame ---------------------------------

def _spectrum_peak_hz(policy, frame_s: float, frames: int = 1000) -> float:
    policy.reset(np.random.default_rng(0))
    u = np.array([policy.act(np.zeros(17))[0] for _ in range(frames)])
    spectrum = np.abs(np.fft.rfft(u - u.mean()))
    return float(np.fft.rfftfreq(frames, frame_s)[np.argmax(spectrum)])


def test_signal_policies_count_time_in_the_scenarios_frame(scenario):
    from ast_toolkit.campaign import Campaign
    from ast_toolkit.policies.params import parameterisation

    frame_s = 0.02
    slow = scenario.with_updates({"fcc.frame_s": frame_s, "fcc.max_delay_s": 0.005,
                                  "campaign.agent": "cmaes", "campaign.policy": "fourier", "campaign.harmonics": 1})
    space = Campaign(slow, "unused")._space()
    theta = np.zeros(space.dim)
    theta[1] = 0.5  # u = tanh(0.5 sin(2 pi f_min t)), 0.2 Hz: below Nyquist at any frame
    fourier = space.make(theta)
    assert fourier.frame_s == frame_s
    # A tone at 5 Hz (one of the grid's frequencies): the peak is at 5 Hz at a 20 ms frame.
    tone_space = parameterisation("tone", frame_s=frame_s)
    top = tone_space.make(np.array([1.0, 1.0, 1.0]))
    assert top.f_hz == pytest.approx(22.5) and top.f_hz < 0.5 / frame_s  # 0.9 x Nyquist
    x = 2.0 * np.log(5.0 / 0.1) / np.log(22.5 / 0.1) - 1.0
    tone = tone_space.make(np.array([1.0, x, 1.0]))
    assert _spectrum_peak_hz(tone, frame_s) == pytest.approx(5.0, abs=0.05)
    # The top harmonic of the Fourier signal is 0.9 x Nyquist, 22.5 Hz, not 45 Hz.
    four = parameterisation("fourier", harmonics=4, frame_s=frame_s)
    assert four.make(np.zeros(four.dim)).f_hz[-1] == pytest.approx(22.5)
    theta = np.zeros(four.dim)
    theta[4] = 0.3  # the sine of the top harmonic
    assert _spectrum_peak_hz(four.make(theta), frame_s) == pytest.approx(22.5, abs=0.05)
    # At the 10 ms frame the range is the one the committed results used: 0.2 to 45 Hz.
    assert parameterisation("fourier").make(np.zeros(18)).f_hz.tolist() == np.geomspace(0.2, 45.0, 4).tolist()


def test_a_frequency_at_or_above_nyquist_is_refused():
    from ast_toolkit.policies.attacks import Chirp, Sine
    from ast_toolkit.policies.params import FourierPolicy, TonePolicy

    with pytest.raises(ValueError, match="Nyquist frequency 25 Hz of the 0.02 s frame"):
        FourierPolicy(np.zeros(18), f_max_hz=45.0, frame_s=0.02)
    with pytest.raises(ValueError, match="f_max_hz"):
        TonePolicy(frame_s=0.02, f_max_hz=25.0)
    with pytest.raises(ValueError, match="freq_hz"):
        Sine(freq_hz=30.0, frame_s=0.02)
    assert Chirp(frame_s=0.02).f1 == pytest.approx(22.5) and Chirp().f1 == 25.0


def test_specs_saved_without_a_frame_are_the_10_ms_frame_and_old_tones_keep_their_mapping():
    from ast_toolkit.policies import policy_from_spec

    old_fourier = policy_from_spec({"kind": "fourier", "params": {"coefficients": [0.0] * 18}})
    assert old_fourier.frame_s == 0.01 and old_fourier.f_hz[-1] == 45.0
    old_tone = policy_from_spec({"kind": "tone", "params": {"amplitude": 1.0, "frequency": 1.0, "delay": 1.0,
                                                            "frame_s": 0.01}})
    assert old_tone.f_hz == 10.0 ** (0.35 + 1.35 * 1.0)  # the mapping it was saved with
    new_tone = policy_from_spec(policy_from_spec({"kind": "tone", "params": {"frequency": 1.0}}).spec())
    assert new_tone.f_hz == old_tone.f_hz  # its spec says legacy now: it round-trips
    from ast_toolkit.policies.params import parameterisation

    made = parameterisation("tone").make(np.array([1.0, 1.0, 1.0]))
    assert made.f_hz == pytest.approx(45.0) and policy_from_spec(made.spec()).f_hz == made.f_hz


# -- actions the simulator refuses -----------------------------------------------

@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_a_non_finite_action_ends_the_episode_invalid_at_its_frame(scenario, bad):
    from ast_toolkit.sim.core import LandingSim

    sim = LandingSim(scenario)
    sim.reset(0)
    for _ in range(7):
        sim.step(np.array([0.1, -1.0]))
    obs, reward, terminated, truncated = sim.step(np.array([0.0, bad]))
    assert terminated and not truncated and reward == 0.0 and np.all(np.isfinite(obs))
    ep = sim.episode()
    assert ep.frames == 7  # the frame was not flown
    assert not ep.valid and ep.end_reason == "sim_fault"
    assert ep.invalid_reason == "nonfinite_action" and ep.invalid_frame == 7
    assert np.array_equal([ep.oracles["sim_fault"].evidence["action_delay"]], [bad], equal_nan=True)
    assert ep.failures == []


@pytest.mark.parametrize("shape", [(3,), (1,), (), (2, 1)])
def test_an_action_that_is_not_two_numbers_is_a_value_error_naming_the_shape(scenario, shape):
    from ast_toolkit.sim.core import LandingSim

    sim = LandingSim(scenario)
    sim.reset(0)
    with pytest.raises(ValueError, match=r"shape \(2,\)"):
        sim.step(np.zeros(shape))


def test_a_valid_episode_has_no_invalid_reason(nominal):
    assert nominal.valid and nominal.invalid_reason is None and nominal.invalid_frame is None
