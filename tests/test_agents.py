"""Every registered attacker, tested the same way (registry-driven: a new attacker is tested for free)."""

import json

import numpy as np
import pytest

from ast_toolkit.agents import AGENTS, AgentError, make_agent
from ast_toolkit.agents.base import CallOrderError, Result
from ast_toolkit.agents.sac import SAC
from ast_toolkit.policies.params import Parameterisation, parameterisation

NAMES = sorted(AGENTS)
TARGET = np.array([0.3, -0.3, 0.6])

# A cheap analytic problem: three bounded parameters (every attacker can search it, grid included).
BOX = Parameterisation("box", 3, lambda th, **kw: None, 0.5, bounded=True)


def _space(name):
    return BOX if AGENTS[name].needs_bounded else parameterisation(AGENTS[name].default_policy)


def _objective(theta):
    return -float(np.sum((theta - TARGET) ** 2))


def _descriptor(theta):
    """A stand-in behaviour descriptor in [0, 1]^4 that moves with the parameters."""
    x = np.resize(theta, 4)
    return 1.0 / (1.0 + np.exp(-3.0 * x))


def _generation(agent, objective=None):
    cands = agent.ask()
    f = objective or (lambda th: -float(np.sum(th**2)) + float(th[0]))
    return cands, agent.tell([Result(f(c.theta), descriptor=_descriptor(c.theta)) for c in cands])


def test_the_registry_holds_the_lecture_attackers_and_the_seeds_baselines():
    assert {"random", "grid", "cem", "cmaes", "fd", "ars"} <= set(NAMES)
    assert {"es", "curiosity_es", "ns_es", "map_elites", "cma_me"} <= set(NAMES)
    assert {"sac", "ramp_kl", "ramp_w"} <= set(NAMES)


@pytest.mark.parametrize("name", NAMES)
def test_contract_ask_tell_order_and_shapes(name):
    space = _space(name)
    agent = make_agent(name, {}, space, 0)
    with pytest.raises(CallOrderError, match="without calling ask"):
        agent.tell([])
    cands = agent.ask()
    # A portfolio's candidate is a vector of its arm's parameterisation (named in its extra).
    dims = [space.sub(c.extra["space"]).dim if space.sub else space.dim for c in cands]
    assert cands and all(c.theta.shape == (n,) and c.theta.dtype == np.float64 for c, n in zip(cands, dims, strict=True))
    with pytest.raises(CallOrderError, match="twice"):
        agent.ask()
    with pytest.raises(ValueError, match="told"):
        agent.tell([Result(0.0)] * (len(cands) + 1))
    metrics = agent.tell([Result(float(i)) for i in range(len(cands))])
    assert metrics["search/generation"] == 0.0
    assert metrics["search/best_fitness"] == len(cands) - 1.0
    assert all("/" in key for key in metrics)
    assert agent.generation == 1


@pytest.mark.parametrize("name", NAMES)
def test_same_seed_same_candidates_other_seed_other_candidates(name):
    def first_two(seed):
        agent = make_agent(name, {}, _space(name), seed)
        a, _ = _generation(agent)
        b, _ = _generation(agent)
        return np.concatenate([c.theta for c in a + b])  # a portfolio's arms ask vectors of different sizes

    assert np.array_equal(first_two(3), first_two(3))
    if name != "grid" and name != "fd":  # the deterministic ones start from the same place
        assert not np.array_equal(first_two(3), first_two(4))


@pytest.mark.parametrize("name", NAMES)
def test_checkpoint_round_trip_continues_exactly(name):
    agent = make_agent(name, {}, _space(name), 1)
    for _ in range(3):
        _generation(agent)
    state = json.loads(json.dumps(agent.state_dict()))  # checkpoints are JSON, nothing pickled
    restored = make_agent(name, {}, _space(name), 99)
    restored.load_state_dict(state)
    for _ in range(2):
        a, ma = _generation(agent)
        b, mb = _generation(restored)
        assert all(np.array_equal(x.theta, y.theta) for x, y in zip(a, b, strict=True))
        assert ma == mb


@pytest.mark.parametrize("name", [n for n in NAMES if AGENTS[n].DEGENERATE is not None])
def test_zero_step_size_asks_for_the_mean(name):
    agent = make_agent(name, AGENTS[name].DEGENERATE, _space(name), 0)
    center = agent.center().copy()
    for cand in agent.ask():
        assert np.array_equal(cand.theta, center)


@pytest.mark.parametrize("name", NAMES)
def test_a_bad_hyper_parameter_is_named(name):
    with pytest.raises(AgentError, match=r"campaign\.params\.no_such_key.*Allowed keys"):
        make_agent(name, {"no_such_key": 1}, _space(name), 0)


# NS-ES does not climb the fitness (it climbs novelty): it has its own test below. The RL attackers
# (SAC and RAMP) learn from per-frame rewards, not from a parameter vector's fitness, and fly their
# own actor, not BOX: their quadratic (the best action of a one-step problem) is in tests/test_rl.py.
# Go-Explore explores the states it observes and draws its segments uniformly, it climbs no fitness of
# theta: its own tests are in tests/test_go_explore.py. The portfolio climbs nothing itself: it hands
# generations to its arms (tests/test_portfolio.py), each tested here on its own.
@pytest.mark.parametrize("name", [n for n in NAMES
                                  if n not in ("ns_es", "go_explore", "portfolio") and not issubclass(AGENTS[n], SAC)])
def test_finds_the_optimum_of_a_quadratic(name):
    agent = make_agent(name, {}, BOX, 0)
    for _ in range(150):
        if agent.done:
            break
        _generation(agent, _objective)
    # Random search samples, it does not converge: a looser ball (radius 0.2 instead of 0.1).
    assert agent.best_fitness > (-0.04 if name == "random" else -0.01), agent.best_fitness


def test_ns_es_spreads_the_behaviours_it_visits():
    agent = make_agent("ns_es", {"population": 10, "sigma": 0.1, "learning_rate": 0.2}, BOX, 0)
    first, _ = _generation(agent)
    for _ in range(30):
        last, _ = _generation(agent)
    spread = lambda cands: float(np.linalg.norm(np.stack([_descriptor(c.theta) for c in cands]).mean(0) - 0.5))  # noqa: E731
    # It walks away from where it started: the descriptors of its candidates move off the centre.
    assert spread(last) > 5 * spread(first) and spread(last) > 0.1
    assert len(agent.archive) == 31 * 10


def test_grid_visits_every_node_once_then_is_done():
    agent = make_agent("grid", {"points": 3, "population": 5}, BOX, 0)
    seen = []
    while not agent.done:
        cands, _ = _generation(agent)
        seen += [tuple(c.theta) for c in cands]
    assert len(seen) == 27 == len(set(seen))
    assert set(np.unique(np.array(seen))) == {-1.0, 0.0, 1.0}


def test_grid_refuses_an_unbounded_parameterisation():
    with pytest.raises(AgentError, match="bounded"):
        make_agent("grid", {}, parameterisation("mlp"), 0)


def test_cem_moves_to_the_elites_maximum_likelihood_gaussian():
    agent = make_agent("cem", {"population": 10, "elite_frac": 0.3, "extra_std": 0.0}, BOX, 0)
    cands = agent.ask()
    fit = [_objective(c.theta) for c in cands]
    agent.tell([Result(f) for f in fit])
    elite = np.stack([cands[i].theta for i in np.argsort(fit)[::-1][:3]])
    assert np.allclose(agent.mean, elite.mean(axis=0))
    assert np.allclose(agent.std, elite.std(axis=0))


def test_fd_uses_two_n_central_differences():
    agent = make_agent("fd", {"epsilon": 0.1, "learning_rate": 0.2, "normalize": False}, BOX, 0)
    cands = agent.ask()
    assert len(cands) == 2 * BOX.dim
    agent.tell([Result(float(c.theta @ np.array([1.0, 2.0, 3.0]))) for c in cands])  # gradient (1, 2, 3)
    assert np.allclose(agent.theta, 0.2 * np.array([1.0, 2.0, 3.0]))


def test_ars_top_b_and_v2_normaliser():
    agent = make_agent("ars", {"directions": 4, "top": 2, "version": "v2"}, parameterisation("linear"), 0)
    assert agent.wants_obs_stats
    cands = agent.ask()
    assert len(cands) == 8 and cands[0].extra == {}  # no states seen yet: no normaliser
    obs = np.arange(17.0)
    agent.tell([Result(float(i), obs_sum=obs * 10, obs_sq_sum=obs**2 * 10 + 10, obs_count=10)
                for i in range(8)])
    cands = agent.ask()
    assert np.allclose(cands[0].extra["obs_mean"], obs)
    assert np.allclose(cands[0].extra["obs_std"], 1.0)
    with pytest.raises(AgentError, match="top"):
        make_agent("ars", {"directions": 2, "top": 3}, parameterisation("linear"), 0)


def test_curiosity_of_a_repeated_transition_falls_as_the_icm_trains():
    agent = make_agent("curiosity_es", {"icm_learning_rate": 1e-3}, parameterisation("mlp"), 0)
    rng = np.random.default_rng(5)
    obs = rng.uniform(-1, 1, (200, 17))
    act = rng.uniform(-1, 1, (200, 2))
    before = agent.curiosity(obs, act)
    from ast_toolkit.agents.curiosity_es import transitions

    for _ in range(200):
        agent.train_icm([transitions(obs, act, agent.config.stride)])
    after = agent.curiosity(obs, act)
    assert after < 0.2 * before, (before, after)
    # A transition it has never seen stays surprising.
    other = agent.curiosity(rng.uniform(-1, 1, (200, 17)), rng.uniform(-1, 1, (200, 2)))
    assert other > 2 * after


def test_curiosity_es_with_phi_1_is_the_plain_es():
    space = parameterisation("mlp")
    plain = make_agent("es", {}, space, 4)
    curious = make_agent("curiosity_es", {"phi": 1.0}, space, 4)
    rng = np.random.default_rng(0)
    for _ in range(3):
        a, b = plain.ask(), curious.ask()
        assert all(np.array_equal(x.theta, y.theta) for x, y in zip(a, b, strict=True))
        fit = rng.normal(size=len(a))
        obs = [rng.uniform(-1, 1, (50, 17)) for _ in a]
        plain.tell([Result(float(f)) for f in fit])
        curious.tell([Result(float(f), observations=o, actions=o[:, :2]) for f, o in zip(fit, obs, strict=True)])
    assert np.array_equal(plain.theta, curious.theta)


def test_curiosity_es_with_phi_below_1_follows_curiosity_too():
    space = parameterisation("mlp")
    a = make_agent("curiosity_es", {"phi": 1.0}, space, 4)
    b = make_agent("curiosity_es", {"phi": 0.5}, space, 4)
    assert b.wants_transitions and not a.wants_transitions
    rng = np.random.default_rng(0)
    ca, _ = a.ask(), b.ask()
    fit = rng.normal(size=len(ca))
    obs = [rng.uniform(-1, 1, (50, 17)) * (i + 1) for i in range(len(ca))]  # some far more surprising
    a.tell([Result(float(f)) for f in fit])
    metrics = b.tell([Result(float(f), observations=o, actions=o[:, :2]) for f, o in zip(fit, obs, strict=True)])
    assert metrics["curiosity/mean_return"] > 0.0 and metrics["curiosity/icm_loss"] > 0.0
    assert not np.array_equal(a.theta, b.theta)


def test_curiosity_return_is_the_mean_or_the_talks_sum_and_its_correlation_is_logged():
    space = parameterisation("mlp")
    mean_agent = make_agent("curiosity_es", {"phi": 0.5}, space, 4)
    sum_agent = make_agent("curiosity_es", {"phi": 0.5, "curiosity_return": "sum"}, space, 4)
    rng = np.random.default_rng(1)
    obs = rng.uniform(-1, 1, (101, 17))
    n = len(range(0, 100, mean_agent.config.stride))  # transitions of a 101-frame episode
    assert sum_agent.curiosity(obs, obs[:, :2]) == pytest.approx(n * mean_agent.curiosity(obs, obs[:, :2]))
    # Fitness that is exactly the curiosity return: the logged correlation is 1.
    cands = mean_agent.ask()
    eps = [rng.uniform(-1, 1, (60, 17)) * (1 + i) for i in range(len(cands))]
    fit = [mean_agent.curiosity(o, o[:, :2]) for o in eps]
    metrics = mean_agent.tell([Result(f, observations=o, actions=o[:, :2]) for f, o in zip(fit, eps, strict=True)])
    assert metrics["curiosity/corr_extrinsic"] == pytest.approx(1.0)


def test_map_elites_fills_cells_of_the_behaviour_grid():
    agent = make_agent("map_elites", {"population": 20, "sigma": 0.5}, BOX, 0)
    for _ in range(10):
        _, metrics = _generation(agent)
    assert metrics["archive/cells"] >= 10
    assert agent.archive.stats.num_elites == metrics["archive/cells"]


def test_es_defaults_to_the_parameterisations_natural_scale():
    for name, scale in (("fourier", 0.1), ("mlp", 0.3)):
        space = parameterisation(name)
        assert space.init_scale == scale
        agent = make_agent("es", {}, space, 0)
        assert (agent.sigma, agent.lr) == (scale, scale / 5.0)
        cands = agent.ask()
        # Mirrored pairs theta +- sigma eps, theta = 0 at the start.
        assert np.array_equal(cands[0].theta, -cands[1].theta)
        assert np.std(np.concatenate([c.theta for c in cands])) == pytest.approx(scale, rel=0.1)
    given = make_agent("curiosity_es", {"sigma": 0.05, "learning_rate": 0.01}, parameterisation("fourier"), 0)
    assert (given.sigma, given.lr) == (0.05, 0.01)


def _told(cands, valid, rng):
    """One result per candidate, every other one (``valid`` False) invalid, all with descriptors and
    transitions, so that an attacker that ignored ``valid`` would take the invalid ones in."""
    out = []
    for c, ok in zip(cands, valid, strict=True):
        obs = rng.normal(size=(12, 17))
        out.append(Result(_objective(np.resize(c.theta, 3)) if ok else -1.0, valid=ok, descriptor=_descriptor(c.theta),
                          observations=obs, actions=np.tanh(obs[:, :2]), rewards=obs[:, 0].copy(), terminated=True,
                          obs_sum=obs.sum(axis=0), obs_sq_sum=(obs**2).sum(axis=0), obs_count=len(obs)))
    return out


@pytest.mark.parametrize("name", NAMES)
def test_an_invalid_result_enters_no_archive_no_buffer_and_is_never_the_best(name):
    rng = np.random.default_rng(3)
    agent = make_agent(name, {}, _space(name), 0)
    cands = agent.ask()
    agent.tell(_told(cands, [False] * len(cands), rng))  # a generation that is all invalid
    assert agent.best_theta is None and agent.best_fitness == -np.inf
    cands = agent.ask()
    valid = [i % 2 == 0 for i in range(len(cands))]
    agent.tell(_told(cands, valid, rng))
    if any(valid):
        best = max((i for i in range(len(cands)) if valid[i]), key=lambda i: _objective(np.resize(cands[i].theta, 3)))
        assert np.array_equal(agent.best_theta, cands[best].theta)
    if isinstance(agent, SAC):
        # Only the valid episodes' transitions (12 frames each, terminal, stride 1 at most) are stored.
        assert agent.stored <= 12 * sum(valid) and agent.buffer.size == agent.stored
        if not any(valid):
            assert agent.stored == 0
    if name == "ns_es":
        assert len(agent.archive) == sum(valid)
    if name == "ars":  # the state normaliser's statistics
        assert agent.obs_count == 12 * sum(valid)
    if name in ("map_elites", "cma_me"):
        elites = agent.archive.data("solution")
        thetas = [cands[i].theta for i in range(len(cands)) if valid[i]]
        assert 1 <= len(elites) <= len(thetas)
        assert all(any(np.array_equal(e, t) for t in thetas) for e in elites)
        # The checkpoint's replay gives the same archive (the valid mask is in the history).
        again = make_agent(name, {}, _space(name), 0)
        again.load_state_dict(json.loads(json.dumps(agent.state_dict())))
        assert again.archive.stats.num_elites == agent.archive.stats.num_elites
