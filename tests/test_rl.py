"""SAC and RAMP: the mixture of the past, the exploration rewards, the unified reward, checkpoints."""

import json

import numpy as np
import pytest
import torch

from ast_toolkit.agents.base import AgentError, Result, make_agent
from ast_toolkit.agents.ramp import (
    MECHANISM_FEATURES,
    LipschitzPotential,
    LogitClassifier,
    MixtureBuffer,
    mechanism_view,
)
from ast_toolkit.agents.sac import Actor, episode_transitions
from ast_toolkit.campaign import Campaign
from ast_toolkit.contract import OBSERVATION
from ast_toolkit.evaluation.local import SerialEvaluator
from ast_toolkit.policies import policy_from_spec
from ast_toolkit.policies.params import GaussianMLPPolicy, parameterisation

from .test_campaign import _rows, _short

torch.set_num_threads(1)
SPACE = parameterisation("gaussian_mlp", hidden=8)
TARGET = np.array([0.3, -0.3])
# Small networks and few updates: every test here trains on a CPU in seconds.
TINY = {"episodes_per_generation": 2, "learning_starts": 0, "critic_hidden": 32, "batch_size": 64,
        "max_updates_per_generation": 20, "classifier_hidden": 32, "classifier_batch": 64, "classifier_updates": 5}
SAC_KEYS = {k for k in TINY if not k.startswith("classifier")}


def _fly(agent, frames=40, seed=0, target=TARGET, terminated=False):
    """One generation on a toy problem: observations drawn per frame, reward -(a - target)^2 summed;
    ``terminated``: each episode ends in a terminal state."""
    cands = agent.ask()
    results = []
    for j, cand in enumerate(cands):
        policy = policy_from_spec(agent.space.make(cand.theta, **cand.extra).spec())
        rng = np.random.default_rng([seed, agent.generation, j])
        policy.reset(rng)
        obs = rng.uniform(-1, 1, (frames, 17))
        act = np.stack([policy.act(o) for o in obs])
        rew = -((act - target) ** 2).sum(axis=1)
        results.append(Result(float(rew.sum()), observations=obs, actions=act, rewards=rew, terminated=terminated))
    return cands, agent.tell(results)


def test_the_numpy_actor_is_the_torch_actor_and_reproducible_from_its_seed():
    torch.manual_seed(0)
    actor = Actor(17, 2, 8)
    policy = GaussianMLPPolicy(actor.flat(), hidden=8, deterministic=True)
    obs = np.random.default_rng(0).uniform(-1, 1, (5, 17))
    with torch.no_grad():
        mean, log_std = actor(torch.as_tensor(obs, dtype=torch.float32))
    assert np.allclose([policy.act(o) for o in obs], np.tanh(mean.numpy()), atol=1e-5)
    assert np.allclose([policy.distribution(o)[1] for o in obs], log_std.exp().numpy(), rtol=1e-4)
    stochastic = policy_from_spec(GaussianMLPPolicy(actor.flat(), hidden=8).spec())
    runs = []
    for seed in (1, 1, 2):
        stochastic.reset(np.random.default_rng(seed))
        runs.append(np.stack([stochastic.act(o) for o in obs]))
    assert np.array_equal(runs[0], runs[1]) and not np.array_equal(runs[0], runs[2])


def test_transitions_of_an_episode_keep_the_terminal_frame_only_when_terminal():
    obs, act, rew = np.arange(10.0)[:, None] * np.ones(17), np.zeros((10, 2)), np.arange(10.0)
    s, _, r, s2, done = episode_transitions(Result(0.0, observations=obs, actions=act, rewards=rew), 1)
    assert len(s) == 9 and np.array_equal(s2[:, 0], s[:, 0] + 1) and not done.any()
    s, _, r, s2, done = episode_transitions(Result(0.0, observations=obs, actions=act, rewards=rew,
                                                   terminated=True), 3)
    assert list(r) == [0, 3, 6, 9] and list(done) == [0, 0, 0, 1] and list(s2[:3, 0]) == [1, 4, 7]
    assert episode_transitions(Result(0.0), 1) is None
    # A monitor trip bootstraps from its own state when trip_terminal is off; landing stays terminal.
    for reason, terminal, last in (("trip", True, 1), ("trip", False, 0), ("landed", False, 1)):
        told = Result(0.0, observations=obs, actions=act, rewards=rew, terminated=True, end_reason=reason)
        s, _, r, s2, done = episode_transitions(told, 3, trip_terminal=terminal)
        assert list(done) == [0, 0, 0, last] and s2[-1, 0] == s[-1, 0] == 9.0


def test_the_mixture_share_of_old_states_follows_one_minus_beta_to_the_k():
    beta, rng = 0.25, np.random.default_rng(0)
    mix = MixtureBuffer(20_000, beta, obs_dim=1)
    mix.update(np.zeros((500, 1), np.float32), rng)  # mu_1 = rho_1: all generation 0
    for k in range(1, 7):
        mix.update(np.full((300, 1), k, np.float32), rng)
        share = np.bincount(mix.states[:, 0].astype(int), minlength=k + 1) / mix.size
        assert share[0] == pytest.approx((1 - beta) ** k, abs=0.012)
        # generation j < k holds beta (1 - beta)^(k - j) of the mixture
        for j in range(1, k + 1):
            assert share[j] == pytest.approx(beta * (1 - beta) ** (k - j), abs=0.012)


def test_the_kl_reward_is_high_on_unseen_states_and_falls_as_they_enter_the_mixture():
    rng = np.random.default_rng(1)
    old = rng.normal(0.0, 0.3, (4000, 17)).astype(np.float32)
    new = rng.normal(1.5, 0.3, (4000, 17)).astype(np.float32)
    beta = 0.25
    mix = MixtureBuffer(8000, beta)
    mix.update(old, rng)
    clf = LogitClassifier(17, 32, 1e-3, 5.0, seed=0)
    rewards = []
    for k in range(1, 7):
        mix.update(new, rng)  # the present enters the mixture, then the classifier learns
        for _ in range(150):
            clf.train_step(new[rng.integers(0, 4000, 128)], mix.sample(128, rng))
        rewards.append(float(clf.reward(new).mean()))
        # the optimum, log rho / mu_k on the new states: -log(1 - (1 - beta)^k)
        assert rewards[-1] == pytest.approx(-np.log(1 - (1 - beta) ** k), abs=0.35), (k, rewards)
    assert rewards[0] > 1.0 and rewards[-1] < 0.5
    assert all(a > b for a, b in zip(rewards, rewards[1:], strict=False))
    assert clf.reward(old).mean() < -3.0  # where the policy no longer goes: a penalty
    assert clf.reward(new).max() <= 5.0 and clf.reward(old).min() >= -5.0  # the clamp


def test_the_wasserstein_potential_is_one_lipschitz_on_sampled_transitions():
    rng = np.random.default_rng(2)
    # A chain of states 0.1 apart along one axis: 30 steps from the past (start) to the present (end).
    chain = np.zeros((31, 17), np.float32)
    chain[:, 0] = np.linspace(0.0, 3.0, 31)
    pot = LipschitzPotential(17, 32, 1e-3, slack=0.01, multiplier=1.0, multiplier_lr=0.5, seed=0)
    for _ in range(1500):
        i = rng.integers(0, 30, 128)
        pot.train_step(chain[rng.integers(27, 31, 128)], chain[rng.integers(0, 4, 128)], chain[i], chain[i + 1])
    f = pot.potential(chain)
    steps = np.abs(np.diff(f))
    assert np.quantile(steps, 0.9) <= 1.1 and steps.max() <= 1.3, steps
    # Not the trivial f = 0: the potential climbs from the past to the present, close to the 27-step bound.
    assert f[27:].mean() - f[:4].mean() > 15.0
    pot.set_offset(chain[:4])
    assert pot.reward(chain[:4]).mean() == pytest.approx(0.0, abs=1e-4)


@pytest.mark.parametrize("ramp", ["ramp_kl", "ramp_w"])
def test_zero_lambdas_are_plain_sac_on_the_attack_reward(ramp):
    sac_params = {k: TINY[k] for k in SAC_KEYS}
    plain = make_agent("sac", sac_params, SPACE, 3)
    quiet = make_agent(ramp, {**TINY, "lambda_exp": 0.0, "lambda_imit": 0.0}, SPACE, 3)
    loud = make_agent(ramp, {**TINY, "lambda_exp": 1.0}, SPACE, 3)
    for _ in range(3):
        a, ma = _fly(plain)
        b, mb = _fly(quiet)
        _fly(loud)
        assert all(np.array_equal(x.theta, y.theta) for x, y in zip(a, b, strict=True))
        assert {k: v for k, v in mb.items() if not k.startswith("ramp/")} == ma
        assert mb["ramp/reward"] == pytest.approx(mb["ramp/r_attack"], abs=1e-6)
    assert np.array_equal(plain.actor_theta(), quiet.actor_theta())
    assert not np.array_equal(plain.actor_theta(), loud.actor_theta())  # the exploration term does act


def test_the_unified_reward_logs_each_term_and_asks_for_nominal_episodes_once():
    agent = make_agent("ramp_kl", {**TINY, "lambda_exp": 0.5, "lambda_imit": 2.0, "nominal_episodes": 1}, SPACE, 0)
    cands, m0 = _fly(agent)
    assert len(cands) == 3 and cands[-1].extra == {"policy": {"kind": "constant_action",
                                                              "params": {"u": 0.0, "delay": -1.0}}}
    cands, m1 = _fly(agent)
    assert len(cands) == 2 and all(c.extra == {} for c in cands)
    for key in ("ramp/r_attack", "ramp/r_exp", "ramp/r_imit", "ramp/reward", "ramp/exp_loss", "ramp/imit_loss"):
        assert np.isfinite(m1[key]), key
    assert m1["ramp/reward"] == pytest.approx(m1["ramp/r_attack"] + 0.5 * m1["ramp/r_exp"] - 2.0 * m1["ramp/r_imit"],
                                              abs=1e-4)
    assert m1["ramp/r_imit"] != 0.0 and m1["ramp/r_exp"] != 0.0


def test_the_mechanism_view_is_height_sink_wheels_and_the_lanes_differences():
    names = [n for n, _ in OBSERVATION]
    obs = np.zeros((2, len(names)), np.float32)
    at = {n: i for i, n in enumerate(names)}
    obs[1, [at["h_agl_ft"], at["hdot_fps"], at["main_wow"], at["t_s"], at["vc_kts"]]] = [0.02, -0.4, 1.0, 0.7, 0.9]
    obs[1, [at["com_mode"], at["mon_mode"], at["com_integrator_deg"], at["mon_integrator_deg"]]] = [1.0, 0.5, 0.3, 0.1]
    obs[1, [at["com_order_deg"], at["mon_order_deg"], at["monitor_count"]]] = [0.25, -0.05, 0.6]
    view = mechanism_view(obs)
    assert [n for n, _, _ in MECHANISM_FEATURES] == ["h_agl", "hdot", "main_wow", "mode_difference",
                                                    "integrator_difference", "order_difference", "monitor_count"]
    assert view.dtype == np.float32 and np.array_equal(view[0], np.zeros(7, np.float32))
    assert np.allclose(view[1], [0.02, -0.4, 1.0, 0.5, 0.2, 0.3, 0.6])  # time and airspeed are not seen


@pytest.mark.parametrize("name", ["ramp_kl", "ramp_w"])
def test_the_classifiers_on_the_mechanism_view_hold_and_score_seven_features(name):
    params = {**TINY, "lambda_imit": 1.0, "explore_on": "mechanism"}
    agent = make_agent(name, params, SPACE, 1)
    for _ in range(2):
        _, metrics = _fly(agent)
    assert agent.mixture.states.shape[1] == agent.recent.states.shape[1] == agent.nominal.states.shape[1] == 7
    assert agent.explorer.net[0].in_features == agent.imitation.net[0].in_features == 7
    assert np.isfinite(metrics["ramp/r_exp"]) and metrics["ramp/r_exp"] != 0.0
    # the same seed on the whole observation learns another actor: the view changes the reward
    plain = make_agent(name, {**TINY, "lambda_imit": 1.0}, SPACE, 1)
    for _ in range(2):
        _fly(plain)
    assert plain.mixture.states.shape[1] == 17
    assert not np.array_equal(plain.actor_theta(), agent.actor_theta())
    with pytest.raises(AgentError, match="explore_on"):
        make_agent(name, {**TINY, "explore_on": "time"}, SPACE, 1)


@pytest.mark.parametrize("name", ["sac", "ramp_kl", "ramp_w", "ramp_kl-mechanism"])
def test_checkpoints_round_trip_through_json_with_transitions(name):
    params = TINY if name == "sac" else {**TINY, "lambda_imit": 1.0}
    params = {k: v for k, v in params.items() if name != "sac" or k in SAC_KEYS}
    if name.endswith("-mechanism"):
        name, params = name.removesuffix("-mechanism"), {**params, "explore_on": "mechanism"}
    agent = make_agent(name, params, SPACE, 1)
    for _ in range(2):
        _fly(agent)
    state = json.loads(json.dumps(agent.state_dict()))  # JSON, nothing pickled
    restored = make_agent(name, params, SPACE, 99)
    restored.load_state_dict(state)
    for _ in range(2):
        a, ma = _fly(agent)
        b, mb = _fly(restored)
        assert all(np.array_equal(x.theta, y.theta) for x, y in zip(a, b, strict=True))
        assert ma == mb


@pytest.mark.slow
def test_sac_learns_the_best_action_of_a_one_step_problem():
    # The RL counterpart of the registry's quadratic: reward -(a - TARGET)^2 per frame, gamma = 0 (a
    # contextual bandit); the actor's mean action must reach TARGET.
    agent = make_agent("sac", {"episodes_per_generation": 2, "learning_starts": 0, "critic_hidden": 32,
                               "batch_size": 64, "gamma": 0.0, "max_updates_per_generation": 60,
                               "updates_per_step": 2.0, "policy_lr": 1e-3, "q_lr": 3e-3}, SPACE, 0)
    for _ in range(15):
        _fly(agent, frames=50)
    actor = GaussianMLPPolicy(agent.actor_theta(), hidden=8, deterministic=True)
    obs = np.random.default_rng(9).uniform(-1, 1, (50, 17))
    mean_action = np.mean([actor.act(o) for o in obs], axis=0)
    assert np.abs(mean_action - TARGET).max() < 0.1, mean_action


def test_sac_refuses_another_parameterisation():
    with pytest.raises(AgentError, match="gaussian_mlp"):
        make_agent("sac", {}, parameterisation("mlp"), 0)


def test_a_tiny_ramp_campaign_with_the_unified_reward(tmp_path):
    params = {**TINY, "episodes_per_generation": 1, "lambda_imit": 1.0, "nominal_episodes": 1}
    sc = _short(agent="ramp_kl", episodes=3, params=params, hidden=8)
    info = Campaign.start(sc, tmp_path / "r", SerialEvaluator(sc)).run()
    assert info["status"] == "finished" and info["generations"] == 2 and info["policy"] == "gaussian_mlp"
    rows = _rows(tmp_path / "r")
    assert [r["generation"] for r in rows] == ["0", "0", "1"] and all(r["valid"] == "1" for r in rows)
    gens = (tmp_path / "r" / "generations.csv").read_text().splitlines()
    metrics = json.loads(gens[-1].split(",", 7)[7].strip('"').replace('""', '"'))
    assert metrics["charts/updates"] > 0 and metrics["ramp/r_imit"] != 0.0
    assert metrics["ramp/r_attack"] >= 0.0  # d, deg
    ckpt = json.loads((tmp_path / "r" / "checkpoint.json").read_text())
    assert ckpt["agent"]["name"] == "ramp_kl" and ckpt["agent"]["agent"]["nominal"]["size"] > 0
