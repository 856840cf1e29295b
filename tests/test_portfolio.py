"""The portfolio attacker: arms switched by their share of the episodes, each on its own
parameterisation, learning from its own results; a resumed portfolio campaign asks what an
uninterrupted one asks."""

import json

import numpy as np
import pytest

from ast_toolkit.agents import AgentError, make_agent
from ast_toolkit.agents.base import Result
from ast_toolkit.policies import policy_from_spec
from ast_toolkit.policies.params import parameterisation
from ast_toolkit.scenario import scenario_from_dict

SPACE = parameterisation("portfolio")
SHORT = scenario_from_dict({"name": "short", "aircraft": {"h_agl_ft": 200.0}})
ARMS = [{"agent": "random", "params": {"population": 2}}, {"agent": "cmaes", "policy": "event", "params": {"population": 4}}]


def _tell_all(agent, fitness=lambda c: float(np.sum(c.theta))):
    cands = agent.ask()
    agent.tell([Result(fitness(c)) for c in cands])
    return cands


def test_each_generation_goes_to_the_arm_furthest_below_its_share():
    agent = make_agent("portfolio", {"arms": ARMS}, SPACE, 0)
    arms, sizes = [], []
    for _ in range(6):
        cands = _tell_all(agent)
        arms.append(agent.current)
        sizes.append(len(cands))
    # episodes after each: [2,0] [2,4] [4,4] [6,4] (tie -> first) [6,8] [8,8]
    assert arms == [0, 1, 0, 0, 1, 0] and sizes == [2, 4, 2, 2, 4, 2]
    assert agent.episodes == [8, 8] and [a.generation for a in agent.arms] == [4, 2]

    weighted = make_agent("portfolio", {"arms": [{**ARMS[0], "share": 3.0}, ARMS[1]]}, SPACE, 0)
    order = []
    for _ in range(5):
        _tell_all(weighted)
        order.append(weighted.current)
    assert order == [0, 1, 0, 0, 0]  # 2/3 < 4/1 until arm 0 has flown 12 of its 3 shares


def test_candidates_carry_their_arms_parameterisation_and_group_and_build_policies():
    agent = make_agent("portfolio", {"arms": ARMS}, SPACE, 0)
    first = agent.ask()
    assert {c.extra["space"] for c in first} == {"mlp"} and {c.group for c in first} == {"random"}
    assert all(c.theta.shape == (SPACE.sub("mlp").dim,) for c in first)
    agent.tell([Result(0.0)] * len(first))
    second = agent.ask()
    assert {c.extra["space"] for c in second} == {"event"} and {c.group for c in second} == {"cmaes"}
    policy = SPACE.make(second[0].theta, **second[0].extra)
    assert policy.spec()["kind"] == "event" and policy_from_spec(policy.spec()).spec() == policy.spec()


def test_an_arm_learns_only_from_its_own_results():
    agent = make_agent("portfolio", {"arms": ARMS}, SPACE, 0)
    for _ in range(4):
        _tell_all(agent)
    cmaes = agent.arms[1]
    assert len(cmaes.history) == 1 and len(cmaes.history[0][0]) == 4  # one generation of its own 4
    assert agent.arms[0].generation == 3


def test_a_state_round_trip_continues_exactly_and_the_arm_histories_stay_append_only():
    arms = [{"agent": "go_explore", "params": {"population": 2}}, {"agent": "cmaes", "params": {"population": 2}}]
    agent = make_agent("portfolio", {"arms": arms}, SPACE, 1)
    assert agent.append_only == ("arm0.flights", "arm1.history")
    obs = np.zeros((5, 17))

    def results(cands):
        return [Result(float(np.sum(c.theta)), observations=obs, actions=np.zeros((5, 2)), rewards=np.zeros(5))
                for c in cands]

    for _ in range(3):
        agent.tell(results(agent.ask()))
    state = json.loads(json.dumps(agent.state_dict()))
    assert {"arm0.flights", "arm1.history"} <= set(state["agent"])
    assert all("history" not in a["agent"] and "flights" not in a["agent"] for a in state["agent"]["arms"])
    restored = make_agent("portfolio", {"arms": arms}, SPACE, 99)
    restored.load_state_dict(state)
    for _ in range(3):
        a, b = agent.ask(), restored.ask()
        assert [(c.theta.tolist(), c.seed, c.group) for c in a] == [(c.theta.tolist(), c.seed, c.group) for c in b]
        agent.tell(results(a))
        restored.tell(results(b))


@pytest.mark.parametrize(("params", "message"), [
    ({"arms": [{"agent": "nope"}]}, r"campaign\.params\.arms\[0\]\.agent = 'nope': allowed: .*cmaes"),
    ({"arms": [{"agent": "portfolio"}]}, r"campaign\.params\.arms\[0\]\.agent = 'portfolio'"),
    ({"arms": [{"agent": "cmaes", "params": {"sigmaa": 1}}]}, r"campaign\.params\.arms\[0\]\.params\.sigmaa: Extra inputs"),
    ({"arms": [{"agent": "cmaes", "policy": "nope"}]}, r"arms\[0\]\.policy = 'nope'"),
    ({"arms": [{"agent": "grid", "policy": "mlp"}]}, r"arms\[0\].*bounded"),
    ({"arms": []}, r"campaign\.params\.arms"),
])
def test_a_bad_arm_is_named(params, message):
    with pytest.raises(AgentError, match=message):
        make_agent("portfolio", params, SPACE, 0)


def test_the_portfolio_needs_its_own_parameterisation():
    with pytest.raises(AgentError, match="portfolio parameterisation"):
        make_agent("portfolio", {}, parameterisation("mlp"), 0)


@pytest.mark.slow
def test_a_resumed_portfolio_campaign_flies_what_an_uninterrupted_one_flies(resumed_flies_the_whole):
    def short(episodes):
        data = {**SHORT.to_dict(), "campaign": {
            "agent": "portfolio", "episodes": episodes, "seed": 3, "backend": "serial",
            "params": {"arms": [{"agent": "go_explore", "params": {"population": 2}},
                                {"agent": "cmaes", "params": {"population": 2}}]}}}
        return scenario_from_dict(data)

    lines = resumed_flies_the_whole(short, 8, 4, files=("history.jsonl", "episodes.csv"))
    kinds = [json.loads(x)["policy"]["kind"] for x in lines]
    assert kinds == ["branch", "branch", "fourier", "fourier"] * 2


def test_the_default_scenario_flies_the_portfolio_and_its_example_arms_are_the_default_arms():
    # The documented example, uncommented, must fly the same campaign as leaving the arms out.
    import tomllib

    from ast_toolkit.agents.portfolio import PortfolioConfig
    from ast_toolkit.scenario import default_scenario_toml

    text = default_scenario_toml()
    head = text.index("[campaign.params]\n")
    block = text[head:text.index("\n\n", head)]
    uncommented = "\n".join(line[2:] if line.startswith("# ") else line for line in block.splitlines())
    arms = tomllib.loads(uncommented)["campaign"]["params"]["arms"]
    assert PortfolioConfig(arms=arms) == PortfolioConfig()
    assert [(a.agent, a.policy, a.share) for a in PortfolioConfig().arms] == [
        ("cmaes", "fourier", 1.0), ("cmaes", "tone", 1.0), ("random", "event", 2.0), ("random", "square", 1.0),
        ("random", "pulse", 1.0), ("grid", "battery", 6.0)]
    assert [a.flat for a in PortfolioConfig().arms] == ["sobol", "sobol", "climb", "climb", "climb", "climb"]
    assert [a.corners for a in PortfolioConfig().arms] == [False, True, False, False, False, False]
    assert tomllib.loads(text)["campaign"]["agent"] == "portfolio"
    # Generations of 12 (cmaes, dimension 18), 7 (cmaes, dimension 3), 10 (random) and 10 (grid, share
    # 6): episodes per share after each: [12, 0, 0, 0, 0, 0] [12, 7, 0, 0, 0, 0] [12, 7, 5, 0, 0, 0]
    # [12, 7, 5, 10, 0, 0] [12, 7, 5, 10, 10, 0] [12, 7, 5, 10, 10, 1.7] [.., 3.3] [.., 5] (tie: the
    # event arm first) [12, 7, 10, 10, 10, 5] [.., 6.7] [.., 8.3].
    agent = make_agent("portfolio", {}, SPACE, 0)
    order = []
    for _ in range(11):
        _tell_all(agent)
        order.append(agent.spaces[agent.current])
    assert order == ["fourier", "tone", "event", "square", "pulse", "battery", "battery", "battery", "event",
                     "battery", "battery"]


def test_a_bad_arm_in_the_scenario_file_is_one_line_naming_the_file_and_key(tmp_path):
    from typer.testing import CliRunner

    from ast_toolkit.cli import app
    from ast_toolkit.scenario import default_scenario_toml

    text = default_scenario_toml().replace(
        '# arms = [\n#     { agent = "cmaes", policy = "fourier", share = 1.0, flat = "sobol" },\n',
        'arms = [\n    { agent = "cmaes", policy = "fourier", share = 1.0 },\n    { agent = "random", share = -1 },\n]\n#', 1)
    assert 'agent = "random", share = -1' in text  # the example was found and replaced
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    result = CliRunner().invoke(app, ["run", str(bad), "--budget", "2", "--backend", "serial",
                                      "--out", str(tmp_path / "run")])
    assert result.exit_code == 2
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {bad}: attacker 'portfolio': campaign.params.arms[1].share: ")
    assert "(got -1)" in lines[0] and "'policy': 'event', 'share': 2.0" in lines[0]  # the default arms
    assert not (tmp_path / "run").exists()


def test_run_json_names_the_arms_as_the_campaigns_policy(tmp_path):
    from ast_toolkit.campaign import Campaign
    from ast_toolkit.evaluation.local import SerialEvaluator

    data = {**SHORT.to_dict(), "campaign": {"agent": "portfolio", "episodes": 1, "seed": 0, "backend": "serial",
                                           "params": {"arms": [{"agent": "random", "params": {"population": 1}},
                                                               {"agent": "cmaes", "policy": "tone", "share": 3}]}}}
    sc = scenario_from_dict(data)
    Campaign.start(sc, tmp_path / "run", SerialEvaluator(sc)).run()
    info = json.loads((tmp_path / "run" / "run.json").read_text())
    assert info["agent"] == "portfolio" and info["policy"] == "arms random/mlp, cmaes/tone; shares 1, 3"
    default = make_agent("portfolio", {}, SPACE, 0)
    assert default.policy_label == ("arms cmaes/fourier+sobol, cmaes/tone+corners+sobol, random/event, random/square, "
                                    "random/pulse, grid/battery; shares 1, 1, 2, 1, 1, 6")
    assert make_agent("cmaes", {}, parameterisation("tone"), 0).policy_label == "tone"
    assert len((tmp_path / "run" / "episodes.csv").read_text().splitlines()) == 2  # one generation of random's 1


def test_an_arms_own_bad_key_is_named_by_its_path_in_the_scenario():
    with pytest.raises(AgentError) as err:
        make_agent("portfolio", {"arms": [{"agent": "cmaes", "params": {"sigma": -1}}]}, SPACE, 0)
    assert "campaign.params.arms[0].params.sigma: Input should be greater than or equal to 0" in str(err.value)
    with pytest.raises(AgentError, match=r"campaign\.params\.arms\[1\]\.policy"):
        make_agent("portfolio", {"arms": [{"agent": "random"}, {"agent": "go_explore", "policy": "mlp"}]}, SPACE, 0)


def test_a_checkpoint_of_other_arms_is_refused_before_anything_is_read():
    from ast_toolkit.agents.torch_codec import OlderCheckpointError

    old = make_agent("portfolio", {"arms": [{"agent": "random", "params": {"population": 2}},
                                            {"agent": "cmaes", "policy": "event"}]}, SPACE, 0)
    _tell_all(old)
    state = old.state_dict()
    new = make_agent("portfolio", {}, SPACE, 0)
    with pytest.raises(OlderCheckpointError, match=r"arms \(random/mlp, cmaes/event\) are not those .* "
                                                   r"\(cmaes/fourier\+sobol, cmaes/tone\+corners\+sobol, random/event, random/square, random/pulse, "
                                                   r"grid/battery\)"):
        new.check_state(state)
    # A checkpoint written before the arms were recorded: told apart by its arms' attackers.
    legacy = {**state, "agent": {k: v for k, v in state["agent"].items() if k != "arm_names"}}
    with pytest.raises(OlderCheckpointError, match=r"arms \(random, cmaes\)"):
        new.check_state(legacy)
    same = make_agent("portfolio", {"arms": [{"agent": "random", "params": {"population": 2}},
                                             {"agent": "cmaes", "policy": "event"}]}, SPACE, 0)
    same.check_state(state)
    same.load_state_dict(state)
    assert same.episodes == old.episodes


def test_every_shipped_scenario_builds_its_attacker(tmp_path):
    from pathlib import Path

    from ast_toolkit.campaign import Campaign
    from ast_toolkit.evaluation.local import SerialEvaluator
    from ast_toolkit.scenario import load_scenario

    files = sorted((Path(__file__).parent.parent / "scenarios").glob("*.toml"))
    assert len(files) >= 5
    for path in files:
        sc = load_scenario(path)
        camp = Campaign.start(sc, tmp_path / path.stem, SerialEvaluator(sc))
        assert camp.agent.name == sc.campaign.agent, path


def test_the_attackers_listing_shows_the_default_arms():
    from typer.testing import CliRunner

    from ast_toolkit.cli import app

    result = CliRunner().invoke(app, ["agents"], env={"COLUMNS": "400"})
    assert result.exit_code == 0 and "PydanticUndefined" not in result.output
    assert "arms=[{'agent': 'cmaes', 'policy': 'fourier', 'flat': 'sobol'}" in result.output


COVER_ARMS = [{"agent": "cmaes", "policy": "tone", "params": {"population": 4}, "flat": "sobol", "flat_tol": 0.1},
              {"agent": "random", "policy": "square", "params": {"population": 3}}]


def _flat_until(agent, generations, spread_at=None):
    """Fly ``generations`` generations with fitness 0 (flat), but sum(theta) at generation ``spread_at``."""
    asked = []
    for g in range(generations):
        cands = agent.ask()
        asked.append((agent.current, agent.covering, cands))
        fit = [float(np.sum(c.theta)) if g == spread_at else 0.0 for c in cands]
        agent.tell([Result(f) for f in fit])
    return asked


def test_an_arm_covers_its_box_with_sobol_points_while_its_fitness_is_flat():
    import ast_toolkit.seeds as seeds
    from ast_toolkit.agents.coverage import Cover

    agent = make_agent("portfolio", {"arms": COVER_ARMS}, SPACE, 0)
    asked = _flat_until(agent, 8)  # arm 0 flies generations 0, 3, 5 and 7
    arm0 = [(cover, cands) for arm, cover, cands in asked if arm == 0]
    assert [cover for cover, _ in arm0] == [False, True, True, True]  # its own first, then covers
    assert agent.arms[0].generation == 1  # the climber was told its own generation only
    assert all(len(c) == 4 for _, c in arm0)  # as many points as its last generation held
    # the covers are the arm's scrambled Sobol' sequence, seeded from its own seed
    arm_seed = int(np.random.default_rng(np.random.SeedSequence([0, seeds.AGENT])).integers(2**31 - 1))
    want = Cover("sobol", 3, np.random.SeedSequence([arm_seed, 0, seeds.COVERAGE])).draw(12)
    got = np.array([c.theta for _, cands in arm0[1:] for c in cands])
    assert np.array_equal(got, want)
    # the random arm (flat = climb, the default) never covers
    assert all(not cover for arm, cover, _ in asked if arm == 1)


def test_a_cover_with_a_spread_hands_the_arm_back_to_its_climber():
    agent = make_agent("portfolio", {"arms": COVER_ARMS}, SPACE, 0)
    asked = _flat_until(agent, 6, spread_at=3)  # arm 0 flies generations 0 (own), 3 (cover), 5
    arm0 = [cover for arm, cover, _ in asked if arm == 0]
    assert arm0 == [False, True, False] and agent.arms[0].generation == 2


def test_a_covering_portfolio_resumes_exactly_and_its_arm_names_say_it_covers():
    agent = make_agent("portfolio", {"arms": COVER_ARMS}, SPACE, 5)
    _flat_until(agent, 4)
    state = json.loads(json.dumps(agent.state_dict()))
    assert state["agent"]["arm_names"] == ["cmaes/tone+sobol", "random/square"]
    restored = make_agent("portfolio", {"arms": COVER_ARMS}, SPACE, 7)
    restored.load_state_dict(state)
    for a, b in zip(_flat_until(agent, 4), _flat_until(restored, 4), strict=True):
        assert a[:2] == b[:2] and [c.theta.tolist() for c in a[2]] == [c.theta.tolist() for c in b[2]]
    climbing = make_agent("portfolio", {"arms": [{**COVER_ARMS[0], "flat": "climb"}, COVER_ARMS[1]]}, SPACE, 5)
    with pytest.raises(AgentError, match=r"cmaes/tone\+sobol"):
        climbing.load_state_dict(state)


def test_a_climbing_arm_is_told_every_flat_generation_as_before():
    arms = [{**COVER_ARMS[0], "flat": "climb"}, COVER_ARMS[1]]
    agent = make_agent("portfolio", {"arms": arms}, SPACE, 0)
    assert not any(cover for _, cover, _ in _flat_until(agent, 6))
    assert agent.arms[0].generation == 3
    assert "cover" not in agent.state_dict()["agent"]


def test_corners_are_the_boundary_values_of_the_box():
    from ast_toolkit.agents.coverage import corners

    c = corners(3)
    assert c.shape == (8, 3) and set(np.unique(c)) == {-1.0, 1.0}
    assert len({tuple(r) for r in c}) == 8 and c[0].tolist() == [-1, -1, -1] and c[-1].tolist() == [1, 1, 1]
    for bad in (0, 7):
        with pytest.raises(ValueError, match="allowed: 1 to 6"):
            corners(bad)


def test_an_arm_flies_its_corners_first_and_its_climber_is_not_told():
    arms = [{**COVER_ARMS[0], "corners": True}, COVER_ARMS[1]]
    agent = make_agent("portfolio", {"arms": arms}, SPACE, 0)
    plain = make_agent("portfolio", {"arms": [{**COVER_ARMS[0], "flat": "climb"}, COVER_ARMS[1]]}, SPACE, 0)
    first = agent.ask()
    assert agent.cornering and [c.theta.tolist() for c in first] == corners_of(3)
    assert all(c.extra["space"] == "tone" and c.group == "cmaes" for c in first)
    agent.tell([Result(float(np.sum(c.theta))) for c in first])  # a spread: no cover after it
    assert agent.arms[0].generation == 0 and agent.episodes == [8, 0]
    asked = _flat_until(agent, 4)  # random thrice (3 episodes each, to pass 8), then the arm's own climb
    own = [cands for arm, cover, cands in asked if arm == 0]
    mine = plain.ask()  # the same arm without corners: its first generation is the same
    assert [c.theta.tolist() for c in own[0]] == [c.theta.tolist() for c in mine]
    state = json.loads(json.dumps(agent.state_dict()))
    assert state["agent"]["arm_names"] == ["cmaes/tone+corners+sobol", "random/square"]
    assert state["agent"]["corners_next"] == [False, None]
    restored = make_agent("portfolio", {"arms": arms}, SPACE, 3)
    restored.load_state_dict(state)
    assert not restored.ask() or not restored.cornering


def corners_of(dim):
    from ast_toolkit.agents.coverage import corners

    return corners(dim).tolist()


def test_corners_of_a_large_or_unbounded_box_are_refused_naming_the_key():
    for policy, why in (("fourier", "unbounded"), ("square", "9 dimensions")):
        with pytest.raises(AgentError, match=rf"campaign\.params\.arms\[0\]\.corners = true: the corners of "
                                             rf"'{policy}' \({why}\)"):
            make_agent("portfolio", {"arms": [{"agent": "cmaes", "policy": policy, "corners": True}]}, SPACE, 0)


NOVELTY_ARMS = [{**COVER_ARMS[0], "flat": "novelty"}, COVER_ARMS[1]]


def _desc_of(theta):
    """A stand-in for the input descriptors: the tone's amplitude and frequency coordinates, in [0, 1]."""
    return np.r_[(np.asarray(theta[:2]) + 1.0) / 2.0, 0.0, 0.0, 0.5]


def _flat_novelty(agent, generations):
    asked = []
    for _ in range(generations):
        cands = agent.ask()
        asked.append((agent.current, agent.covering, cands))
        agent.tell([Result(0.0, input_descriptor=_desc_of(c.theta)) for c in cands])
    return asked


def test_a_novelty_cover_mutates_the_most_novel_inputs_flown_and_draws_a_quarter_fresh():
    from ast_toolkit.agents.coverage import NoveltyCover

    cover = NoveltyCover(2, np.random.SeedSequence(0), k=1)
    assert cover.draw(4).shape == (4, 2)  # an empty archive: all uniform
    archive = np.array([[0.0, 0.0], [0.05, 0.0], [0.0, 0.05], [0.9, -0.9]])
    for theta in archive:
        cover.add(theta, np.r_[theta, 0.0])  # descriptors = theta
    nov = cover.novelty()
    assert int(np.argmax(nov)) == 3 and nov[:3] == pytest.approx([0.05, 0.05, 0.05])  # the lone point is the most novel
    drawn = cover.draw(8)
    assert drawn.shape == (8, 2) and np.all(np.abs(drawn) <= 1.0)
    # Without mutation noise the 6 mutants are their parents: most novel first (the lone point),
    # then the others in archive order (ties), cycled; the last 2 of 8 are uniform draws.
    cover.SIGMA = 0.0
    drawn = cover.draw(8)
    assert np.array_equal(drawn[:6], archive[[3, 0, 1, 2, 3, 0]])
    assert not any(np.array_equal(row, a) for row in drawn[6:] for a in archive)


def test_a_novelty_arm_archives_every_input_it_flies_and_resumes_exactly():
    agent = make_agent("portfolio", {"arms": NOVELTY_ARMS}, SPACE, 5)
    assert agent.append_only == ("arm0.history", "arm0.novelty")
    asked = _flat_novelty(agent, 6)  # arm 0 flies generations 0, 3, 5
    arm0 = [(cover, cands) for arm, cover, cands in asked if arm == 0]
    assert [cover for cover, _ in arm0] == [False, True, True] and agent.arms[0].generation == 1
    assert len(agent.covers[0].rows) == 12  # its own 4 and two covers of 4, each with its 5 descriptors
    assert len(agent.covers[0].rows[0]) == 3 + 5
    state = json.loads(json.dumps(agent.state_dict()))
    assert state["agent"]["arm_names"] == ["cmaes/tone+novelty", "random/square"]
    assert len(state["agent"]["arm0.novelty"]) == 12
    restored = make_agent("portfolio", {"arms": NOVELTY_ARMS}, SPACE, 7)
    restored.load_state_dict(state)
    for a, b in zip(_flat_novelty(agent, 4), _flat_novelty(restored, 4), strict=True):
        assert a[:2] == b[:2] and [c.theta.tolist() for c in a[2]] == [c.theta.tolist() for c in b[2]]
    sobol = make_agent("portfolio", {"arms": COVER_ARMS}, SPACE, 5)
    with pytest.raises(AgentError, match=r"cmaes/tone\+novelty"):
        sobol.load_state_dict(state)


def test_input_descriptors_of_real_episodes(scripted, nominal_max_delay, scenario):
    from ast_toolkit.measures.behaviour import INPUT_DESCRIPTORS, input_descriptors

    bang = input_descriptors(scripted("bangbang"))
    still = input_descriptors(nominal_max_delay)
    assert len(INPUT_DESCRIPTORS) == 5 and bang.shape == still.shape == (5,)
    amp, f_u, at_limit, onset, _ = bang
    assert amp == pytest.approx(1.0) and f_u > 0.9 and at_limit == pytest.approx(1.0) and onset == pytest.approx(1.0)
    assert still.tolist() == [0.0, 0.0, 0.0, 0.0, 1.0]  # no input, the largest delay
    from ast_toolkit.measures.behaviour import DESCRIPTORS, descriptors

    given = descriptors(scripted("bangbang"), scenario)[DESCRIPTORS.index("f_u")]
    assert np.array_equal(input_descriptors(scripted("bangbang"), f_u=float(given)), bang)  # the same f_u


@pytest.mark.slow
def test_a_resumed_novelty_campaign_flies_what_an_uninterrupted_one_flies(resumed_flies_the_whole):
    def short(episodes):
        data = {**SHORT.to_dict(), "campaign": {
            "agent": "portfolio", "episodes": episodes, "seed": 3, "backend": "serial",
            "params": {"arms": [{"agent": "cmaes", "policy": "tone", "flat": "novelty", "flat_tol": 1000.0,
                                 "params": {"population": 2}}]}}}
        return scenario_from_dict(data)

    lines = resumed_flies_the_whole(short, 8, 4, files=("history.jsonl", "episodes.csv"))
    assert len(lines) == 8


def test_the_battery_arm_flies_each_scripted_attack_once_in_order_then_retires():
    from ast_toolkit.policies.battery import BATTERY_SIZE, battery, battery_attack

    agent = make_agent("portfolio", {}, SPACE, 0)
    flown, total = [], 0
    while not agent.arms[-1].done:
        cands = _tell_all(agent, fitness=lambda c: 0.0)
        total += len(cands)
        flown += [SPACE.make(c.theta, **c.extra).spec() for c in cands if c.extra["space"] == "battery"]
    assert [battery_attack(spec)[0].spec() for spec in battery()] == flown and len(flown) == BATTERY_SIZE == 139
    # Its share is the other arms' together: it has flown its last attack by about twice its size.
    assert 2 * BATTERY_SIZE - 20 <= total <= 2 * BATTERY_SIZE + 20
    for _ in range(5):  # retired: the other arms share the generations
        _tell_all(agent, fitness=lambda c: 0.0)
        assert agent.spaces[agent.current] != "battery"
