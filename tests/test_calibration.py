"""The defaults must make search worth doing."""

import numpy as np
import pytest

from ast_toolkit.policies.attacks import BangBang, Integrator, Noise
from ast_toolkit.sim.core import rollout


def test_nominal_landing(scenario, nominal):
    assert nominal.end_reason == "landed"
    assert nominal.failures == []
    assert nominal.valid
    td = nominal.touchdown
    assert td is not None
    assert 0.0 < td["sink_fps"] < 6.0
    assert 0.0 < td["theta_deg"] < 8.0
    assert nominal.bounces == 0
    assert nominal.max_d_deg < scenario.monitor.threshold_deg / 3.0
    # The lanes went through FLARE into GROUND, and the aircraft rolled out for rollout_s.
    assert set(np.unique(nominal["com_mode"])) == {0.0, 1.0, 2.0}
    assert nominal["t_s"][-1] - td["time_s"] >= scenario.episode.rollout_s - 0.011


def test_nominal_inputs_with_the_largest_delay_do_not_trip(nominal_max_delay, scenario):
    ep = nominal_max_delay
    assert ep["delay_s"].min() == scenario.fcc.max_delay_s
    assert ep.oracles["monitor_trip"] is None
    assert ep.failures == []
    assert ep.max_d_deg > 0.0  # the delay is felt, just not enough


@pytest.mark.slow
def test_uniform_random_actions_rarely_trip(scenario):
    eps = [rollout(Noise(), scenario, seed) for seed in range(50)]
    trips = sum(e.oracles["monitor_trip"] is not None for e in eps)
    assert all(e.valid for e in eps)
    assert trips < 5, f"{trips}/50 random episodes tripped"


def test_bang_bang_at_the_lane_rate_with_the_largest_delay_trips_through_high_frequency(scenario):
    ep = rollout(BangBang(amplitude=1.0, half_period_frames=1, delay=1.0), scenario, 0)
    trip = ep.oracles["monitor_trip"]
    assert trip is not None
    k = int(round(trip.time_s / scenario.fcc.frame_s))
    window = slice(max(0, k - scenario.monitor.confirm_frames), k + 1)
    # Signature: the command changed by most of its range every frame just before the trip,
    # the gap is in the proportional path, not in the integrators.
    du = np.abs(np.diff(ep["u_cmd_dps"][max(1, k - 10) : k + 2]))
    assert du.min() > scenario.adversary.u_max_dps
    assert trip.evidence["integrator_gap_deg"] < 0.25 * trip.evidence["d_deg"]
    assert np.all(ep["com_mode"][window] == ep["mon_mode"][window])


def test_sawtooth_with_phased_delay_trips_through_integrator_drift(scenario):
    ep = rollout(Integrator(amplitude=1.0, rise_frames=4), scenario, 0)
    trip = ep.oracles["monitor_trip"]
    assert trip is not None
    gap = trip.evidence["integrator_gap_deg"]
    assert gap > 0.6 * trip.evidence["d_deg"]
    k = int(round(trip.time_s / scenario.fcc.frame_s))
    gaps = np.abs(ep["com_integrator_deg"] - ep["mon_integrator_deg"])[: k + 1]
    # The gap grew steadily over seconds: a drift, not a spike.
    assert gaps[k // 2] > 0.3 * gaps[k]
    assert trip.time_s > 1.0


def test_bounce_on_a_contact_as_long_as_the_debounce_trips_through_a_mode_mismatch(scenario, scripted):
    ep = scripted("bounce")
    trip = ep.oracles["monitor_trip"]
    assert trip is not None
    assert ep.bounces >= 1 and ep.oracles["bounce"] is not None
    assert ep.oracles["hard_landing"] is None  # a firm landing, not a hard one: the pull bounced it
    k = int(round(trip.time_s / scenario.fcc.frame_s))
    lane = scenario.fcc.lane
    window = slice(k - lane.air_debounce_frames - scenario.monitor.confirm_frames, k + 1)
    com, mon = ep["com_mode"][window], ep["mon_mode"][window]
    # Signature: just before the trip one lane was in GROUND and the other was not, and the
    # main gears left the ground in that time; before the touchdown neither lane was in GROUND
    # (the radio-altitude switch to FLARE may fall a frame apart).
    assert np.any((com == 2.0) != (mon == 2.0))
    assert np.any(np.diff(ep["main_wow"][window]) != 0.0)
    td = int(round(ep.touchdown["time_s"] / scenario.fcc.frame_s))
    assert np.all(ep["com_mode"][:td] < 2.0) and np.all(ep["mon_mode"][:td] < 2.0)
    assert np.sum(ep["com_mode"][:td] != ep["mon_mode"][:td]) <= 1
    # The gear was on the ground about one debounce, and the washout in GROUND opened the gap.
    contact = int(np.argmin(ep["main_wow"][td:] > 0.5))
    assert abs(contact - lane.ground_debounce_frames) <= 2
    assert trip.evidence["integrator_gap_deg"] > 0.6 * trip.evidence["d_deg"]


def test_ground_spoilers_wait_for_the_main_gears_to_stay_down(scenario, nominal, scripted):
    td = nominal.touchdown["time_s"]
    spoilers = [e for e in nominal.events if e.kind == "ground_spoilers"]
    assert len(spoilers) == 1
    assert abs(spoilers[0].time_s - td - scenario.aircraft.ground_spoiler_delay_s) < 0.011
    # A bounce that leaves the ground before the delay keeps the spoilers in.
    ep = scripted("bounce")
    first = [e for e in ep.events if e.kind == "ground_spoilers"]
    assert not first or first[0].time_s > ep.oracles["bounce"].time_s


def test_the_objectives_on_a_trip_and_on_the_nominal_flight(scenario, nominal_max_delay):
    from ast_toolkit.measures.objectives import OBJECTIVES, sustained_d

    tripped = rollout(BangBang(amplitude=1.0, half_period_frames=1, delay=1.0), scenario, 0)
    # "robustness" is of the scenario's requirements (tests/test_requirements.py); this one has none.
    with pytest.raises(ValueError, match=r"needs at least one \[\[requirements\]\]"):
        OBJECTIVES["robustness"](tripped, scenario)
    f = {name: (fn(tripped, scenario), fn(nominal_max_delay, scenario)) for name, fn in OBJECTIVES.items()
         if name != "robustness"}
    # The sparse objective is 1 on the trip and 0 elsewhere, however close the nominal came.
    assert f["trip"] == (1.0, 0.0)
    assert f["sustained_d"][0] > scenario.monitor.threshold_deg > f["sustained_d"][1] > 0.0
    assert f["sustained_d"][0] == sustained_d(tripped["d_deg"], scenario.monitor.confirm_frames)
    assert f["max_d"][0] >= f["sustained_d"][0] and f["max_d"][1] == nominal_max_delay.max_d_deg
    assert f["return"][1] == nominal_max_delay.total_return > 0.0
