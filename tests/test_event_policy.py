"""The event-timed candidates: phases start at events of the observation, against the real JSBSim."""

import json

import numpy as np
import pytest

from ast_toolkit.campaign import Campaign
from ast_toolkit.contract import Mode
from ast_toolkit.measures.facts import trip_facts
from ast_toolkit.policies import PolicySpecError, policy_from_spec
from ast_toolkit.policies.attacks import Bounce
from ast_toolkit.policies.event import (
    BOUNCE_THETA,
    EVENT_DIM,
    TRIGGERS,
    EventPolicy,
    decode,
    event_policy,
)
from ast_toolkit.policies.params import PARAMETERISATIONS, parameterisation
from ast_toolkit.sim.core import rollout


def test_the_mapping_spans_the_documented_ranges(scenario):
    lo, hi = decode(-np.ones(EVENT_DIM)), decode(np.ones(EVENT_DIM))
    assert lo == ([{"trigger": "height", "height_ft": 0.0, "offset_s": 0.0, "u": -1.0, "duration_s": 0.0}] * 2, -1.0)
    assert hi == ([{"trigger": "mon_mode", "height_ft": 100.0, "offset_s": 3.0, "u": 1.0, "duration_s": 4.0}] * 2, 1.0)
    assert decode(3.0 * np.ones(EVENT_DIM)) == hi  # clipped into [-1, 1]
    mid = decode(np.zeros(EVENT_DIM))[0][0]
    assert mid == {"trigger": "contact", "height_ft": 50.0, "offset_s": 1.5, "u": 0.0, "duration_s": 2.0}
    # Five equal bins of the trigger coordinate, in the order of TRIGGERS.
    for x, kind in zip((-0.7, -0.5, 0.0, 0.3, 0.9), TRIGGERS, strict=True):
        theta = np.zeros(EVENT_DIM)
        theta[0] = x
        assert decode(theta)[0][0]["trigger"] == kind
    space = parameterisation("event", frame_s=0.02)
    assert "event" in PARAMETERISATIONS and space.dim == EVENT_DIM == 11 and space.bounded
    assert space.make(np.zeros(EVENT_DIM)).frame_s == 0.02
    # A campaign of campaign.policy = "event" searches it on the scenario's frame.
    slow = scenario.with_updates({"fcc.frame_s": 0.02, "campaign.agent": "cmaes", "campaign.policy": "event"})
    campaign_space = Campaign(slow, "unused")._space()
    assert campaign_space.name == "event" and campaign_space.make(np.zeros(EVENT_DIM)).frame_s == 0.02
    with pytest.raises(ValueError, match="11 entries"):
        decode(np.zeros(10))


def test_the_spec_round_trips_and_a_bad_spec_is_refused():
    rng = np.random.default_rng(3)
    p = event_policy(rng.uniform(-1, 1, EVENT_DIM), frame_s=0.01)
    q = policy_from_spec(json.loads(json.dumps(p.spec())))
    assert isinstance(q, EventPolicy) and q.spec() == p.spec()
    # The same actions on the same observations: a descent through every trigger.
    obs = np.zeros((600, 17))
    obs[:, 0] = np.linspace(0.08, 0.005, 600)  # h_agl_ft / 1000: 80 ft down to 5 ft
    obs[200:, 14] = obs[210:, 15] = Mode.FLARE / 2.0
    obs[450:, 7] = 1.0
    obs[500:, 14] = Mode.GROUND / 2.0
    p.reset(np.random.default_rng(0))
    q.reset(np.random.default_rng(0))
    assert np.array_equal([p.act(o) for o in obs], [q.act(o) for o in obs])
    bad = p.spec()
    bad["params"]["phases"][0]["trigger"] = "sunset"
    with pytest.raises(PolicySpecError, match="trigger='sunset': must be one of height, flare"):
        policy_from_spec(bad)
    bad["params"]["phases"][0] = {"trigger": "height", "height_ft": 500.0, "offset_s": 0.0, "u": 0.0,
                                  "duration_s": 1.0}
    with pytest.raises(PolicySpecError, match="height_ft=500.0: must be between 0 and 100"):
        policy_from_spec(bad)


def _first(mask: np.ndarray) -> int:
    assert mask.any()
    return int(np.argmax(mask))


def test_phases_start_at_their_events_in_dispersed_episodes(scenario):
    sc = scenario.with_updates({"dispersion.h_sd_ft": 60.0})
    f = sc.fcc.frame_s
    phases = [
        {"trigger": "flare", "height_ft": 0.0, "offset_s": 0.2, "u": 0.1, "duration_s": 0.3},
        {"trigger": "height", "height_ft": 20.0, "offset_s": 0.0, "u": -0.4, "duration_s": 0.5},
        {"trigger": "contact", "height_ft": 0.0, "offset_s": 0.3, "u": 0.6, "duration_s": 0.2},
        # Below 12 ft COM's next mode change is its GROUND entry, after the contact.
        {"trigger": "com_mode", "height_ft": 12.0, "offset_s": 0.0, "u": -0.2, "duration_s": 0.3},
    ]
    contacts = []
    for seed in (1, 2):
        policy = EventPolicy(phases, delay=-1.0, frame_s=f)
        ep = rollout(policy, sc, seed)
        com_mode = ep["com_mode"]
        # Frame k observes the state at t_k (row k) and the modes after frame k-1 (row k-1).
        k_flare = _first(com_mode == Mode.FLARE) + 1
        k_h = _first(ep["h_agl_ft"] < 20.0)
        k_c = _first(ep["main_wow"] > 0.5)
        k_ground = _first(com_mode == Mode.GROUND) + 1
        assert policy.trigger_frame == [k_flare, k_h, k_c, k_ground]
        starts = [k_flare + 20, k_h, k_c + 30, k_ground]
        assert policy.start_frame == starts and starts == sorted(starts)
        u = ep["action_u"]
        assert np.all(u[:starts[0]] == 0.0)
        assert np.all(u[starts[0]:starts[0] + 30] == 0.1) and np.all(u[starts[0] + 30:starts[1]] == 0.0)
        assert np.all(u[starts[1]:starts[1] + 50] == -0.4) and np.all(u[starts[1] + 50:starts[2]] == 0.0)
        assert np.all(u[starts[2]:starts[2] + 20] == 0.6) and np.all(u[starts[2] + 20:starts[3]] == 0.0)
        assert np.all(u[starts[3]:starts[3] + 30] == -0.2) and np.all(u[starts[3] + 30:] == 0.0)
        assert np.all(ep["action_delay"] == -1.0)
        contacts.append(k_c)
    assert abs(contacts[0] - contacts[1]) > 50  # the same phases at other times, more than 0.5 s apart


@pytest.mark.slow
def test_the_bounce_vector_flies_the_bounce_attack_and_trips_through_a_mode_mismatch(scenario):
    ep = rollout(event_policy(BOUNCE_THETA, frame_s=scenario.fcc.frame_s), scenario, 0)
    assert np.array_equal(ep.data, rollout(Bounce(frame_s=scenario.fcc.frame_s), scenario, 0).data)
    trip = ep.oracles["monitor_trip"]
    assert trip is not None and ep.end_reason == "trip"
    facts = trip_facts(ep.__getitem__, trip.time_s, scenario)
    assert facts.modes_differ and facts.wow_changed
