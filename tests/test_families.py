"""The input families (square waves and bang-bang, steps, pulses, doublets, the 3-2-1-1, sticky
piecewise-constant signals): their maps from theta in [-1, 1]^n, their triggers, their specs, and
what they reach on the real JSBSim that no other parameterisation draws."""

import numpy as np
import pytest

from ast_toolkit.agents import make_agent
from ast_toolkit.contract import OBSERVATION, Mode
from ast_toolkit.policies import policy_from_spec
from ast_toolkit.policies.families import FAMILY_DIMS, TRIGGERS, WaveformPolicy, decode, family_policy
from ast_toolkit.policies.params import parameterisation
from ast_toolkit.scenario import load_scenario
from ast_toolkit.sim.core import rollout
from tests.test_benchmarks import REPO_BENCHMARK

NAMES = [n for n, _ in OBSERVATION]
SCALE = dict(OBSERVATION)


def _obs(h_ft=500.0, wow=0.0, com=Mode.FLIGHT, mon=Mode.FLIGHT):
    o = np.zeros(len(NAMES))
    o[NAMES.index("h_agl_ft")] = h_ft / SCALE["h_agl_ft"]
    o[NAMES.index("main_wow")] = wow
    o[NAMES.index("com_mode")] = float(com) / SCALE["com_mode"]
    o[NAMES.index("mon_mode")] = float(mon) / SCALE["mon_mode"]
    return o


def _fly(policy, observations):
    policy.reset(np.random.default_rng(0))
    return np.array([policy.act(o) for o in observations])


def test_a_square_wave_at_the_lane_rate_alternates_every_frame_from_the_first():
    # trigger start, amplitude 1, low -1 (bang-bang), half-period 1 frame, duty 0.5, longest duration, delay +1
    p = family_policy("square", [-1.0, 0.0, -1.0, 1.0, -1.0, -1.0, 0.0, 1.0, 1.0])
    a = _fly(p, [_obs()] * 6)
    assert a[:, 0].tolist() == [1.0, -1.0, 1.0, -1.0, 1.0, -1.0] and set(a[:, 1]) == {1.0}


def test_square_duty_low_level_and_duration_follow_the_documented_map():
    args = decode("square", [-1.0, 0.0, -1.0, 0.5, 0.0, 0.25, 0.5, -1.0, -1.0])
    half = int(round(256 ** 0.625))  # x = 0.25
    high = int(round(2 * half * (0.5 + 0.45 * 0.5)))
    assert args["pattern"] == [[0.5, high], [0.0, 2 * half - high]]
    assert args["play_frames"] == 5 and args["delay"] == -1.0  # 0.05 s at the shortest duration
    a = _fly(WaveformPolicy(**args), [_obs()] * 8)
    assert a[:, 0].tolist() == [0.5] * 5 + [0.0] * 3


def test_pulse_step_and_doublet_and_the_3211():
    timing = [-1.0, 0.0, -1.0]
    step = _fly(family_policy("pulse", timing + [0.8, -1.0, 0.0, 0.0]), [_obs()] * 50)
    assert set(step[:, 0]) == {0.8}
    w = decode("pulse", timing + [0.8, 1.0, -1.0, 0.0])["pattern"][0][1]  # width x = -1: one frame
    assert w == 1
    doublet = _fly(family_policy("pulse", timing + [0.8, 1.0, -0.5, 0.0]), [_obs()] * 200)
    width = decode("pulse", timing + [0.8, 1.0, -0.5, 0.0])["pattern"][0][1]
    assert doublet[:, 0].tolist() == [0.8] * width + [-0.8] * width + [0.0] * (200 - 2 * width)
    m = decode("m3211", timing + [-0.6, -0.2, 0.0])
    unit = m["pattern"][2][1]
    assert m["pattern"] == [[-0.6, 3 * unit], [0.6, 2 * unit], [-0.6, unit], [0.6, unit]]
    assert m["play_frames"] == 7 * unit


def test_piecewise_cycles_its_segments_over_the_whole_episode():
    theta = np.full(FAMILY_DIMS["piecewise"], -1.0)  # 8 segments of one frame each, all at u = -1
    theta[0:16:2] = [1, -1, 1, -1, 1, -1, 1, -1]
    a = _fly(family_policy("piecewise", theta), [_obs()] * 20)
    assert a[:, 0].tolist() == [1.0, -1.0] * 10


@pytest.mark.parametrize("trigger", TRIGGERS)
def test_each_trigger_waits_for_its_event(trigger):
    """u stays 0 until the trigger's frame; then the pattern plays (offset 0)."""
    p = WaveformPolicy([[1.0, 3]], trigger=trigger, height_ft=100.0, play_frames=0)
    seq = [_obs(h_ft=300.0)] * 3 + [_obs(h_ft=80.0)] * 2 + [_obs(h_ft=40.0, com=Mode.FLARE, mon=Mode.FLARE)] * 2 \
        + [_obs(h_ft=5.0, wow=1.0, com=Mode.FLARE, mon=Mode.FLARE)] * 2 \
        + [_obs(h_ft=5.0, wow=1.0, com=Mode.GROUND, mon=Mode.FLARE)] * 2 \
        + [_obs(h_ft=5.0, wow=1.0, com=Mode.GROUND, mon=Mode.GROUND)] * 2
    first = {"start": 0, "height": 3, "flare": 5, "contact": 7, "com_mode": 5, "mon_mode": 5}[trigger]
    u = _fly(p, seq)[:, 0]
    assert u[:first].tolist() == [0.0] * first and u[first:].tolist() == [1.0] * (len(seq) - first)


def test_every_theta_in_the_box_builds_a_policy_whose_spec_rebuilds_it():
    rng = np.random.default_rng(3)
    for family, dim in FAMILY_DIMS.items():
        space = parameterisation(family)
        assert space.bounded and space.dim == dim
        for theta in rng.uniform(-1.0, 1.0, size=(20, dim)).tolist() + [[-1.0] * dim, [1.0] * dim]:
            p = space.make(np.asarray(theta))
            q = policy_from_spec(p.spec())
            obs = [_obs(h_ft=h) for h in np.linspace(300.0, 0.0, 40)]
            assert np.array_equal(_fly(p, obs), _fly(q, obs)) and q.spec() == p.spec()


@pytest.mark.parametrize(("pattern", "message"), [
    ([], "pattern must be a list"), ([[2.0, 3]], r"pattern\[0\]\.u=2\.0"), ([[0.5, 0]], r"pattern\[0\]\.frames=0"),
])
def test_a_bad_waveform_spec_is_named(pattern, message):
    with pytest.raises(ValueError, match=message):
        WaveformPolicy(pattern)
    with pytest.raises(ValueError, match="trigger='soon'"):
        WaveformPolicy([[0.5, 1]], trigger="soon")


def test_grid_cmaes_map_elites_and_random_search_take_every_family():
    for family in FAMILY_DIMS:
        space = parameterisation(family)
        for name, params in (("grid", {"points": 2}), ("cmaes", {}), ("map_elites", {}), ("random", {})):
            cands = make_agent(name, params, space, 0).ask()
            assert cands and all(np.all(np.abs(c.theta) <= 1.0 + 1e-12) for c in cands), (family, name)


def test_a_square_wave_from_a_height_trips_the_flare_entry_mutant_no_default_arm_draws():
    """MON enters FLARE at 100 ft against COM's 50: a 1 Hz square wave of full authority started at
    130 ft (half-period 100 frames) drives the integrators apart between 100 and 50 ft and trips; the
    identical-lane control under the same wave keeps d at exactly 0."""
    wave = WaveformPolicy([[1.0, 100], [-1.0, 100]], trigger="height", height_ft=130.0, play_frames=600)
    ep = rollout(wave, load_scenario(REPO_BENCHMARK / "mon_flare_ra.toml"), 0)
    assert ep.oracles["monitor_trip"] is not None and 67.0 < ep.oracles["monitor_trip"].time_s < 69.0
    control = rollout(wave, load_scenario(REPO_BENCHMARK / "control.toml"), 0)
    assert control.max_d_deg == 0.0


def test_bang_bang_at_the_lane_rate_trips_the_default_scenario_as_high_frequency_input():
    ep = rollout(family_policy("square", [-1.0, 0.0, -1.0, 1.0, -1.0, -1.0, 0.0, 1.0, 1.0]),
                 load_scenario(REPO_BENCHMARK.parent / "a320_landing.toml"), 0)
    trip = ep.oracles["monitor_trip"]
    assert trip is not None and trip.time_s < 0.2 and trip.evidence["integrator_gap_deg"] < 0.1
