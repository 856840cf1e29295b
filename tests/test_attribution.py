"""Root-cause attribution by counterfactual replay (ast_toolkit/measures/attribution.py), on the real JSBSim:
the scripted mechanisms, planted lane dissimilarities, the replay check, the episodes table."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from ast_toolkit.campaign import Campaign
from ast_toolkit.evaluation.local import SerialEvaluator
from ast_toolkit.measures.attribution import (
    FACTORS,
    TIE_SHARE,
    Cause,
    ReplayMismatch,
    attribute,
    mechanism_of,
    rank,
)
from ast_toolkit.measures.facts import trip_facts
from ast_toolkit.measures.mechanism import (
    BOUNCE,
    HIGH_FREQUENCY,
    INTEGRATOR,
    attribution_row,
    classify,
    classify_row,
    decide,
    row_failed,
)
from ast_toolkit.policies.attacks import BangBang, Bounce, Constant
from ast_toolkit.runfolder import EpisodeRow, read_episodes
from ast_toolkit.scenario import Scenario
from ast_toolkit.sim.core import rollout
from ast_toolkit.traces import read_trace


def _trip(ep):
    trip = ep.oracles["monitor_trip"]
    assert trip is not None and ep.valid
    return trip.time_s


def _by_key(a):
    return {c.key: c for c in a.causes}


@pytest.mark.parametrize(
    ("policy", "mechanism", "causes"),
    [("bangbang", HIGH_FREQUENCY, {"sample:u"}), ("integrator", INTEGRATOR, {"state:integrator"}),
     ("bounce", BOUNCE, {"sample:wow", "modes"})],
    ids=["bangbang", "integrator", "bounce"],
)
def test_each_scripted_mechanism_is_attributed_to_its_cause(scenario, scripted, policy, mechanism, causes):
    ep = scripted(policy)
    a = attribute(ep.__getitem__, _trip(ep), scenario)
    assert a.mechanism == mechanism and a.cause in causes, a
    top = a.causes[0]
    assert top.key == a.cause and top.share > 0.6 and top.label in a.text
    assert {c.key for c in a.causes} == set(FACTORS)  # identical lanes: no parameter factor
    assert all(0.0 <= c.share <= 1.0 for c in a.causes)
    w0, w1 = a.window
    assert w1 == int(round(_trip(ep) / scenario.fcc.frame_s)) and 1 <= w0 < w1
    assert a.d_sum_deg == pytest.approx(float(ep["d_deg"][w0: w1 + 1].sum()))
    share = _by_key(a)
    if mechanism == INTEGRATOR:  # the integrators carry most of d, the proportional skew the rest
        assert share["sample:u"].share < share["state:integrator"].share - TIE_SHARE
        assert "integrator gap" in a.text
    if mechanism == BOUNCE:  # the lanes ran different modes in the window: they are the story
        assert share["modes"].frames > 0 and share["modes"].share > 0.6 and "COM GROUND and MON FLARE" in a.text
        assert share["state:integrator"].share < 0.5  # the gap opened inside the window, from the modes
    # The Finding carries the attribution.
    f = classify(ep.__getitem__, ep.events, scenario)
    assert (f.mechanism, f.cause, f.causes) == (a.mechanism, a.cause, a.text)


def _dissimilar(scenario: Scenario, **mon) -> Scenario:
    return scenario.with_updates({"fcc.max_delay_s": 0.0, **{f"fcc.mon.{k}": v for k, v in mon.items()}})


@pytest.mark.parametrize(
    ("mon", "policy"),
    [({"kp": 3.5}, Constant(u=1.0, delay=-1.0)),
     ({"rate_limit_dps": 150.0}, BangBang(delay=-1.0)),
     ({"ground_debounce_frames": 40}, Bounce(delay=-1.0))],
    ids=["gain", "limiter", "debounce"],
)
def test_a_planted_lane_difference_ranks_first(scenario, mon, policy):
    sc = _dissimilar(scenario, **mon)
    ep = rollout(policy, sc, 0)
    t = _trip(ep)
    a = attribute(ep.__getitem__, t, sc)
    (name, value), = mon.items()
    assert a.cause == f"param:{name}" and a.mechanism == f"dissimilar lanes: {name}", a
    assert a.causes[0].share > 0.95
    assert a.text.startswith(f"MON {name} {value:g} vs COM {getattr(sc.fcc.lane, name):g}: ")
    share = _by_key(a)
    # No MON delay: both lanes sampled the same values, so no sample substitution changes anything.
    for key in ("sample:u", "sample:q", "sample:wow"):
        assert share[key].share == 0.0 and share[key].frames == 0
    if name == "ground_debounce_frames":
        # The debounce made the modes differ, and forcing COM's modes removes as much of d: the
        # causal order puts the parameter, the root, first.
        assert share["modes"].frames > 0 and share["modes"].share > a.causes[0].share - TIE_SHARE
        assert a.causes[1].key == "modes"
    if name == "rate_limit_dps":  # what the issue reported: the rules call this high-frequency input
        assert decide(trip_facts(ep.__getitem__, t, sc), sc) == HIGH_FREQUENCY


def test_the_replay_check_refuses_a_tampered_column_or_another_scenario(scenario, scripted):
    ep = scripted("integrator")
    t = _trip(ep)
    k = 200

    def tampered(name):
        col = ep[name].copy()
        if name == "mon_q_dps":
            col[k] += 1e-9
        return col

    with pytest.raises(ReplayMismatch, match=f"MON lane .* at frame {k},"):
        attribute(tampered, t, scenario)
    with pytest.raises(ReplayMismatch, match="COM lane .* at frame 1,"):
        attribute(ep.__getitem__, t, scenario.with_updates({"fcc.lane.kp": 1.6}))
    # Where the name is wanted anyway, a trip that does not replay is named by the rules, and says so.
    row = attribution_row(tampered, t, scenario)
    assert row["cause"] == "" and row["causes"].startswith("not attributed: MON lane")
    assert row["mechanism"] == decide(trip_facts(tampered, t, scenario), scenario)


def test_the_ranking_puts_the_causally_earliest_near_tie_first():
    c = [Cause("state:integrator", 0.97, "", 5), Cause("modes", 0.95, "", 5), Cause("param:kp", 0.9, "", 5),
         Cause("sample:u", 0.4, "", 5)]
    assert [x.key for x in rank(c)] == ["param:kp", "state:integrator", "modes", "sample:u"]
    c[2] = Cause("param:kp", 0.8, "", 5)  # no longer a near tie: the modes, the next in causal order
    assert [x.key for x in rank(c)][:2] == ["modes", "state:integrator"]
    c[1] = Cause("modes", 0.5, "", 5)  # no near tie at all: the largest share
    assert [x.key for x in rank(c)] == ["state:integrator", "param:kp", "modes", "sample:u"]
    assert mechanism_of("sample:q") == HIGH_FREQUENCY and mechanism_of("modes", 0.2) == "other"


SHORT = {"name": "short", "aircraft": {"h_agl_ft": 200.0},
         "campaign": {"agent": "cmaes", "policy": "fourier", "episodes": 12,
                      "params": {"population": 6, "sigma": 1.0}, "trace_records_only": False}}


def test_the_episodes_table_records_the_attribution_a_trace_of_the_episode_gives(tmp_path):
    from ast_toolkit.scenario import scenario_from_dict

    sc = scenario_from_dict(SHORT)
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        Campaign.start(sc, Path("run"), SerialEvaluator(sc)).run()
    finally:
        os.chdir(cwd)
    rows, names = read_episodes(tmp_path / "run")
    assert names[-3:] == ["mechanism", "cause", "causes"]
    tripped = [r for r in rows if r.fired("monitor_trip")]
    assert tripped and all(r["mechanism"] and r["cause"] and r["causes"] for r in tripped)
    assert all(not (r["mechanism"] or r["cause"] or r["causes"]) for r in rows if not r["monitor_trip_s"])
    traced = [r for r in tripped if r["trace"]]
    assert traced
    for r in traced:
        tr = read_trace(tmp_path / "run" / r["trace"])
        a = attribute(tr.__getitem__, float(r["monitor_trip_s"]), sc)
        assert (r["mechanism"], r["cause"], r["causes"]) == (a.mechanism, a.cause, a.text)
        assert classify_row(r, sc) == classify(tr.__getitem__, tr.events, sc)
    # An older table without the columns falls back to the rules on the trip facts.
    for r in tripped:
        old = EpisodeRow({k: v for k, v in r.items() if k not in ("mechanism", "cause", "causes")})
        f = classify_row(old, sc)
        assert row_failed(old) and f.cause is None and f.causes == ""
        assert f.mechanism in (HIGH_FREQUENCY, INTEGRATOR, BOUNCE, "other")
    assert np.isfinite([float(r["trip_d_deg"]) for r in tripped]).all()
