"""The branching search (Go-Explore) and its open-loop branch policies, against the real JSBSim."""

import csv
import json

import numpy as np
import pytest

from ast_toolkit.agents import AgentError, make_agent
from ast_toolkit.agents.base import Result
from ast_toolkit.agents.go_explore import CHOSEN, CUT, FLIGHT, LEVEL, SEEN
from ast_toolkit.campaign import Campaign
from ast_toolkit.contract import AIRCRAFT_COLUMNS, COLUMN_INDEX, OBS_DIM
from ast_toolkit.evaluation.base import Task, run_task
from ast_toolkit.evaluation.local import SerialEvaluator
from ast_toolkit.policies import PolicySpecError, policy_from_spec
from ast_toolkit.policies.branch import BranchPolicy, StickyPolicy, p_keep
from ast_toolkit.policies.params import parameterisation
from ast_toolkit.scenario import scenario_from_dict
from ast_toolkit.sim.core import rollout
from ast_toolkit.sim.replay import replay_trace
from ast_toolkit.traces import read_trace

# A short approach (200 ft, about 20 s), with dispersion on: the episode seed changes the start.
SHORT = scenario_from_dict({"name": "short", "aircraft": {"h_agl_ft": 200.0}, "dispersion": {"h_sd_ft": 20.0}})
OBS = np.zeros(OBS_DIM)


def _actions(policy, frames):
    policy.reset(np.random.default_rng(0))
    return np.array([policy.act(OBS) for _ in range(frames)])


def test_a_sticky_segment_is_a_function_of_its_seed_and_its_frame():
    toggling = dict(hold=-1.0, u_mean=0.0, u_spread=1.0, delay_mean=1.0, delay_spread=-1.0)
    a = _actions(StickyPolicy(seed=3, **toggling), 200)
    assert np.array_equal(a, _actions(StickyPolicy(seed=3, **toggling), 200))
    assert not np.array_equal(a, _actions(StickyPolicy(seed=4, **toggling), 200))
    # Hold -1: a new u every frame (near the frame rate), mostly clipped to +-1 (two clipped draws of
    # one sign in a row repeat the value); the median change per frame is most of the range; the
    # delay held at +1.
    assert np.all(a[:, 1] == 1.0) and np.mean(np.diff(a[:, 0]) != 0.0) > 0.6
    assert np.mean(np.abs(a[:, 0]) == 1.0) > 0.5 and np.median(np.abs(np.diff(a[:, 0]))) > 0.5
    # Hold +1: a mean hold of 3 s, so a second of the same pull is common; u_mean 1 and no spread: a held pull.
    assert p_keep(1.0, 0.01) == pytest.approx(1.0 - 1.0 / 300.0) and p_keep(-1.0, 0.01) == 0.0
    pull = _actions(StickyPolicy(seed=1, hold=1.0, u_mean=1.0, u_spread=-1.0, delay_mean=1.0, delay_spread=-1.0), 100)
    assert np.all(pull == [1.0, 1.0])
    drift = _actions(StickyPolicy(seed=2, hold=1.0, u_mean=0.3, u_spread=-0.8, delay_mean=0.0), 600)
    changes = int(np.sum(np.any(np.diff(drift, axis=0) != 0.0, axis=1)))
    assert 0 < changes < 10 and np.all(np.abs(drift[:, 0] - 0.3) < 0.3 * 4)
    # After ``frames`` frames the segment flies the nominal action.
    short = _actions(StickyPolicy(seed=3, frames=50, **toggling), 80)
    assert np.array_equal(short[:50], a[:50]) and np.all(short[50:] == [0.0, -1.0])


def test_a_chain_acts_with_the_last_segment_started_on_that_segments_clock():
    rows = [[0, 1, 0, -1.0, 0.0, 1.0, 1.0, -1.0], [40, 2, 30, 0.5, -0.5, 0.0, 0.0, 0.0], [100, 3, 0, 1.0, 1.0, -1.0,
                                                                                           -1.0, -1.0]]
    chain = _actions(BranchPolicy(rows), 160)
    for (start, seed, frames, *shape), end in zip(rows, (40, 100, 160), strict=True):
        alone = _actions(StickyPolicy(seed, frames, *shape), end - start)
        assert np.array_equal(chain[start:end], alone)
    spec = BranchPolicy(rows).spec()
    assert np.array_equal(_actions(policy_from_spec(json.loads(json.dumps(spec))), 160), chain)
    # Before the first segment starts: nominal.
    assert np.all(_actions(BranchPolicy([[10, 1, 0, -1.0, 0.0, 1.0, 1.0, -1.0]]), 10) == [0.0, -1.0])
    for bad, what in (([[5, 1, 0, 0.0, 0.0, 0.0, 0.0, 0.0], [5, 2, 0, 0.0, 0.0, 0.0, 0.0, 0.0]], "must increase"),
                      ([[0, 1, 0, 0.0, 2.0, 0.0, 0.0, 0.0]], r"segments\[0\]\.u_mean=2\.0"),
                      ([[0, 1, 0, 0.0]], r"segments\[0\]: must be a row of 8"),
                      ([[-1, 1, 0, 0.0, 0.0, 0.0, 0.0, 0.0]], "start_frame=-1")):
        with pytest.raises(PolicySpecError, match=what):
            policy_from_spec({"kind": "branch", "params": {"segments": bad}})


def _fly(cands, space, scenario=SHORT):
    """Fly candidates: (outcomes, results) as the campaign tells them (with observations)."""
    outs = [run_task(Task(i, c.seed, space.make(c.theta, **c.extra).spec(), record_obs=True), scenario)
            for i, c in enumerate(cands)]
    return outs, [Result(float(o.episode.max_d_deg), observations=o.observations) for o in outs]


@pytest.fixture(scope="module")
def explored():
    """Two generations of go_explore on the short approach: every candidate, outcome and state."""
    space = parameterisation("branch", frame_s=SHORT.fcc.frame_s)
    agent = make_agent("go_explore", {"population": 3, "root_fraction": 0.0, "explore_frames": 200}, space, 5)
    gens = []
    for _ in range(2):
        state = json.loads(json.dumps(agent.state_dict()))
        cands = agent.ask()
        outs, results = _fly(cands, space)
        metrics = agent.tell(results)
        gens.append((state, cands, outs, metrics))
    return agent, space, gens


def test_a_return_flies_the_recorded_episode_bit_for_bit_up_to_the_cut(explored):
    agent, space, gens = explored
    (_, roots, root_outs, _), (_, returns, return_outs, _) = gens
    assert len({c.seed for c in roots}) == len(roots)  # fresh episode seeds for the roots
    by_seed = {o.seed: o.episode for o in root_outs}
    aircraft = [COLUMN_INDEX[c] for c in AIRCRAFT_COLUMNS]
    checked = 0
    for cand, out in zip(returns, return_outs, strict=True):
        cut = cand.extra["start"]
        parent = by_seed[cand.seed]  # the cell's episode seed: a root's
        assert cut > 0 and cand.extra["prefix"] and all(r[0] < cut for r in cand.extra["prefix"])
        assert np.array_equal(out.episode.data[:cut], parent.data[:cut])  # every column, every frame
        assert np.array_equal(out.episode.data[cut, aircraft], parent.data[cut, aircraft])  # the state at the cut
        assert not np.array_equal(out.episode.data[cut:cut + 200, COLUMN_INDEX["action_u"]],
                                  parent.data[cut:cut + 200, COLUMN_INDEX["action_u"]])  # then it explores
        checked += 1
    assert checked == len(returns) == 3
    # The episode seed matters: the same chain flown with another seed (another start) does not return.
    cand = returns[0]
    other = rollout(space.make(cand.theta, **cand.extra), SHORT, cand.seed + 1)
    parent = by_seed[cand.seed]
    assert not np.array_equal(other.data[:cand.extra["start"]], parent.data[:cand.extra["start"]])


def test_the_archive_grows_and_cells_are_chosen(explored):
    agent, _, gens = explored
    (_, _, _, m0), (_, returns, _, m1) = gens
    assert m0["go_explore/cells"] >= 20 and m1["go_explore/cells"] >= m0["go_explore/cells"]
    assert m1["go_explore/new_cells"] == m1["go_explore/cells"] - m0["go_explore/cells"]
    assert sum(cell[CHOSEN] for cell in agent.cells.values()) == len(returns)
    # Each cell holds the flight that reached it and the frame where that flight first did.
    flown = [o.observations for o in gens[0][2] + gens[1][2]]  # flight i is the i-th candidate asked
    keys = [[".".join(str(int(x)) for x in p) for p in agent.cell_parts(obs)] for obs in flown]
    for key, cell in agent.cells.items():
        assert keys[cell[FLIGHT]][cell[CUT]] == key and key not in keys[cell[FLIGHT]][:cell[CUT]]
        assert cell[SEEN] == sum(key in k for k in keys)
    # Selection: fewer visits weigh more, and a cell nearer a trip (a higher level) weighs more.
    keys = list(agent.cells)[:2]
    a, b = (agent.cells[k] for k in keys)
    a[SEEN], a[CHOSEN], a[LEVEL], b[SEEN], b[CHOSEN], b[LEVEL] = 1, 0, 0, 9, 3, 0
    w = agent.weights(keys)
    assert w[0] > w[1]
    b[LEVEL] = 4
    assert agent.weights(keys)[1] == pytest.approx(w[1] * 1.5**4)


def test_a_restored_state_asks_the_same_candidates(explored):
    agent, space, gens = explored
    state = json.loads(json.dumps(agent.state_dict()))
    again = make_agent("go_explore", {"population": 3, "root_fraction": 0.0, "explore_frames": 200}, space, 77)
    again.load_state_dict(state)
    a, b = agent.ask(), again.ask()
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x.theta, y.theta) and x.extra == y.extra and x.seed == y.seed
    # The state of the first generation, restored, asks that generation's returns again.
    state1, returns = gens[1][0], gens[1][1]
    fresh = make_agent("go_explore", {"population": 3, "root_fraction": 0.0, "explore_frames": 200}, space, 0)
    fresh.load_state_dict(state1)
    for x, y in zip(fresh.ask(), returns, strict=True):
        assert np.array_equal(x.theta, y.theta) and x.extra == y.extra and x.seed == y.seed


def test_an_invalid_result_enters_no_cell_and_counts_no_visit(explored):
    _, space, gens = explored
    state = gens[1][0]
    agent = make_agent("go_explore", {"population": 3, "root_fraction": 0.0, "explore_frames": 200}, space, 0)
    agent.load_state_dict(state)
    before = json.dumps(agent.cells)
    cands = agent.ask()
    obs = gens[1][2][0].observations
    agent.tell([Result(-1.0, valid=False, observations=obs) for _ in cands])
    after = {k: v for k, v in agent.cells.items()}
    # Only the choice counts moved (the candidates were asked); no cell is new and none was seen again.
    assert set(after) == set(json.loads(before))
    assert all(after[k][SEEN] == v[SEEN] and after[k][CUT] == v[CUT] for k, v in json.loads(before).items())


def test_go_explore_refuses_a_policy_that_cannot_return():
    with pytest.raises(AgentError, match="flies the branch parameterisation.*not 'fourier'"):
        make_agent("go_explore", {}, parameterisation("fourier"), 0)
    with pytest.raises(AgentError, match=r"campaign\.params\.d_edges"):
        make_agent("go_explore", {"d_edges": [0.5, 0.25]}, parameterisation("branch"), 0)


def test_a_chain_stays_small_and_bounded_after_many_returns():
    """Synthetic observations (a descent whose d grows with time): the returns go deeper, never past
    max_depth, and every candidate's spec stays about 60 bytes a segment."""
    space = parameterisation("branch")
    agent = make_agent("go_explore", {"population": 6, "root_fraction": 0.0, "max_depth": 3}, space, 1)
    rng = np.random.default_rng(0)
    depths, sizes = [], []
    for _ in range(20):
        cands = agent.ask()
        results = []
        for c in cands:
            spec = space.make(c.theta, **c.extra).spec()
            depths.append(len(spec["params"]["segments"]))
            empty = {"kind": spec["kind"], "params": {**spec["params"], "segments": []}}
            sizes.append((len(json.dumps(spec)) - len(json.dumps(empty))) / depths[-1])
            t = np.arange(2000)
            obs = np.zeros((2000, OBS_DIM))
            obs[:, 0] = 0.2 * (1 - t / 2000) + 0.002 * rng.random()  # 200 ft to the ground, in units of 1000 ft
            obs[:, 11] = np.clip(t / 2000 + 0.3 * rng.standard_normal(2000), 0, None)
            results.append(Result(0.0, observations=obs))
        agent.tell(results)
    assert max(depths) == 3 and min(depths) == 1
    assert max(sizes) < 70  # bytes per segment in JSON
    assert len(json.dumps(agent.state_dict())) < 2000 * len(agent.cells)


@pytest.mark.slow
def test_a_short_campaign_on_the_default_scenario_trips_the_monitor(tmp_path):
    # Measured: seed 0 trips first at its 20th episode (generation 2 of 8 candidates), at the
    # touchdown: a return to a contact cell that pulls (landing bounce / mode mismatch).
    sc = scenario_from_dict({"campaign": {"agent": "go_explore", "episodes": 24, "seed": 0, "backend": "serial"}})
    info = Campaign.start(sc, tmp_path / "run", SerialEvaluator(sc)).run()
    assert info["episodes"] == 24 and info["trips"] >= 1 and info["first_trip"]["episodes"] <= 24
    # Its finding replays like any other: the candidate's spec and seed fly the same trip again.
    index = info["first_trip"]["episode"]
    line = [json.loads(x) for x in (tmp_path / "run" / "candidates.jsonl").read_text().splitlines()][index]
    again = rollout(policy_from_spec(line["policy"]), sc, line["seed"])
    assert again.oracles["monitor_trip"].time_s == pytest.approx(info["first_trip"]["time_s"])
    assert len(json.dumps(line["policy"])) < 60 * 24 + 200
    # And its trace re-flies bit for bit from the file alone (`ast-toolkit replay`).
    with open(tmp_path / "run" / "episodes.csv", newline="") as f:
        traced = [r["trace"] for r in csv.DictReader(f) if r["monitor_trip_s"] and r["trace"]]
    assert traced and replay_trace(read_trace(tmp_path / "run" / traced[0])).identical


@pytest.mark.slow
def test_a_resumed_campaign_asks_what_an_uninterrupted_one_asks(resumed_flies_the_whole):
    """The flights live in history.jsonl (append-only); the resumed archive is the same one."""
    def short(episodes):
        data = {**SHORT.to_dict(), "campaign": {"agent": "go_explore", "episodes": episodes, "seed": 2,
                                                 "backend": "serial", "params": {"population": 2}}}
        return scenario_from_dict(data)

    lines = resumed_flies_the_whole(short, 6, 4, files=("history.jsonl",))
    assert any(json.loads(x)["policy"]["params"]["segments"][-1][0] > 0 for x in lines)  # returns among them
