"""Curiosity-ES's variants: RND, descriptor novelty, random ICM features, rank normalisation, and the
ICM's feature-collapse diagnostic (the default ICM is covered by tests/test_agents.py)."""

import json

import numpy as np
import pytest
import torch

from ast_toolkit.agents import make_agent
from ast_toolkit.agents.base import Result
from ast_toolkit.agents.curiosity_es import centred_ranks, transitions
from ast_toolkit.policies.params import parameterisation

VARIANTS = {
    "icm-random-features": {"icm_encoder": "random"},
    "rnd": {"intrinsic": "rnd"},
    "descriptor": {"intrinsic": "descriptor", "descriptor_k": 3},
    "icm-rank": {"normalise": "rank"},
    "rnd-rank": {"intrinsic": "rnd", "normalise": "rank"},
}
SPACE = parameterisation("mlp")


def _results(cands, rng):
    """Results with synthetic episodes: observations of varied scale and length, a descriptor that
    moves with the candidate, a fitness; the last one invalid (no descriptor, no transitions)."""
    out = []
    for i, c in enumerate(cands[:-1]):
        obs = rng.uniform(-1, 1, (40 + 7 * i, 17)) * (1 + i % 4)
        desc = 1.0 / (1.0 + np.exp(-3.0 * c.theta[:4]))
        out.append(Result(float(rng.normal()), observations=obs, actions=obs[:, :2], descriptor=desc))
    return out + [Result(-5.0, valid=False)]


def _fly(agent, generations, rng):
    thetas, metrics = [], []
    for _ in range(generations):
        cands = agent.ask()
        metrics.append(agent.tell(_results(cands, rng)))
        thetas.append(np.concatenate([c.theta for c in cands]))
    return thetas, metrics


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_variant_learns_resumes_exactly_and_is_seeded(variant):
    params = {"phi": 0.5, **VARIANTS[variant]}
    agent = make_agent("curiosity_es", params, SPACE, 1)
    _, metrics = _fly(agent, 3, np.random.default_rng(0))
    assert all(m["curiosity/mean_return"] > 0.0 for m in metrics)
    assert np.linalg.norm(agent.theta) > 0.0
    state = json.loads(json.dumps(agent.state_dict()))  # JSON, nothing pickled
    restored = make_agent("curiosity_es", params, SPACE, 99)
    restored.load_state_dict(state)
    ta, ma = _fly(agent, 2, np.random.default_rng(5))
    tb, mb = _fly(restored, 2, np.random.default_rng(5))
    assert all(np.array_equal(x, y) for x, y in zip(ta, tb, strict=True)) and ma == mb
    # The same seed flies the same candidates and learns the same; another seed does not.
    same, other = (make_agent("curiosity_es", params, SPACE, seed) for seed in (1, 2))
    ts, ms = _fly(same, 3, np.random.default_rng(0))
    to, _ = _fly(other, 3, np.random.default_rng(0))
    assert ms == metrics and np.array_equal(same.theta, np.asarray(state["agent"]["theta"]))
    assert not np.array_equal(ts[0], to[0]) and not np.array_equal(same.theta, other.theta)


def test_variant_keys_change_what_the_update_sees():
    """Each variant ends elsewhere than the default from the same seed and the same episodes."""
    ends = {}
    for name, params in {"default": {}, **VARIANTS}.items():
        agent = make_agent("curiosity_es", {"phi": 0.5, **params}, SPACE, 1)
        _fly(agent, 2, np.random.default_rng(0))
        ends[name] = agent.theta
    names = sorted(ends)
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            assert not np.array_equal(ends[a], ends[b]), (a, b)


def test_rnd_is_more_curious_about_novel_observations_than_repeated_ones():
    agent = make_agent("curiosity_es", {"intrinsic": "rnd", "icm_learning_rate": 1e-3}, SPACE, 0)
    rng = np.random.default_rng(5)
    seen = rng.uniform(-1, 1, (400, 17))
    act = np.zeros((400, 2))
    before = agent.curiosity(seen, act)
    for _ in range(200):
        agent.train_icm([transitions(seen, act, 1)])
    after = agent.curiosity(seen, act)
    novel = agent.curiosity(rng.uniform(-1, 1, (400, 17)) + 2.0, act)  # states away from the seen ones
    assert after < 0.3 * before, (before, after)
    assert novel > 3 * after, (novel, after)
    # The target network is fixed: only the predictor learns.
    target = {k: v.clone() for k, v in agent.rnd.target.state_dict().items()}
    agent.train_icm([transitions(seen, act, 1)])
    assert all(torch.equal(v, agent.rnd.target.state_dict()[k]) for k, v in target.items())


def test_descriptor_curiosity_is_the_distance_to_the_archive_and_needs_no_transitions():
    agent = make_agent("curiosity_es", {"intrinsic": "descriptor", "descriptor_k": 2}, SPACE, 0)
    assert not agent.wants_transitions and agent.append_only == ("archive",)
    assert make_agent("curiosity_es", {}, SPACE, 0).append_only == ()
    cands = agent.ask()
    repeated = np.array([0.2, 0.1, 0.3, 0.0])
    step = np.array([0.01, 0.0, 0.0, 0.0])
    results = [Result(0.0, descriptor=repeated + i * step) for i in range(len(cands) - 1)]
    metrics = agent.tell(results + [Result(0.0, valid=False)])
    assert metrics["curiosity/archive"] == len(cands) - 1  # the invalid episode stays out
    # k = 2 nearest of the archive: distance 0 and 0.01 from a repeated descriptor.
    assert agent.descriptor_novelty(repeated) == pytest.approx([0.005])
    novel = np.array([0.9, 0.8, 0.7, 0.6])
    assert agent.descriptor_novelty(novel)[0] == pytest.approx(np.mean(np.sort(
        np.linalg.norm(agent.archive - novel, axis=1))[:2]))
    assert agent.descriptor_novelty(novel)[0] > 50 * agent.descriptor_novelty(repeated)[0]


def test_feature_std_falls_when_the_icm_features_collapse():
    agent = make_agent("curiosity_es", {}, SPACE, 0)
    states = np.random.default_rng(2).uniform(-1, 1, (300, 17))
    healthy = agent.feature_std(states)
    last = agent.icm.encoder[-2]  # the features' linear layer, before the tanh
    stds = []
    with torch.no_grad():
        for scale in (0.5, 0.1, 0.0):  # shrink the features towards one constant point
            last.weight.mul_(scale)
            last.bias.fill_(0.3)
            stds.append(agent.feature_std(states))
    assert healthy > 0.05 and stds[0] < healthy and stds[1] < 0.2 * stds[0]
    assert stds[2] == 0.0  # every state mapped to tanh(0.3): collapsed
    metrics = agent.tell([Result(0.0, observations=states, actions=states[:, :2])] * len(agent.ask()))
    assert metrics["curiosity/feature_std"] == 0.0


def test_random_features_stay_fixed_while_learned_ones_move():
    rng = np.random.default_rng(3)
    obs = rng.uniform(-1, 1, (300, 17))
    act = rng.uniform(-1, 1, (300, 2))
    moved = {}
    for encoder in ("learned", "random"):
        agent = make_agent("curiosity_es", {"icm_encoder": encoder, "icm_learning_rate": 1e-2}, SPACE, 0)
        before = [p.clone() for p in agent.icm.encoder.parameters()]
        forward = [p.clone() for p in agent.icm.forward_model.parameters()]
        for _ in range(20):
            agent.train_icm([transitions(obs, act, 1)])
        moved[encoder] = any(not torch.equal(a, b) for a, b in zip(before, agent.icm.encoder.parameters(), strict=True))
        assert any(not torch.equal(a, b) for a, b in zip(forward, agent.icm.forward_model.parameters(), strict=True))
    assert moved == {"learned": True, "random": False}


def test_centred_ranks():
    assert np.array_equal(centred_ranks(np.array([3.0, 1.0, 2.0, 2.0, 0.0])), [0.5, -0.25, 0.125, 0.125, -0.5])
    assert np.array_equal(centred_ranks(np.zeros(6)), np.zeros(6))  # a sparse objective with no trip
    assert np.array_equal(centred_ranks(np.array([7.0])), [0.0])
    # One trip among 28 (the sparse objective): z gives it ~5.2, its rank 0.5; the rest share a rank.
    trip = np.r_[1.0, np.zeros(27)]
    assert centred_ranks(trip)[0] == 0.5 and np.all(centred_ranks(trip)[1:] == centred_ranks(trip)[1])
