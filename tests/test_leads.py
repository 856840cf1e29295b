"""LEADS: the successor representation against its closed form, the novelty as the paper writes it,
the skills on the real environment, checkpoints, and a campaign with a trace per skill."""

import itertools
import json

import numpy as np
import pytest
import torch
from sklearn.linear_model import LogisticRegression
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler
from torch import nn
from typer.testing import CliRunner

from ast_toolkit.agents.base import make_agent
from ast_toolkit.agents.leads import (
    SuccessorLearner,
    _Anchors,
    fold_skill,
    successor_td_loss,
    with_skill,
)
from ast_toolkit.campaign import Campaign, episode_seed
from ast_toolkit.cli import app
from ast_toolkit.contract import OBS_DIM
from ast_toolkit.evaluation.local import SerialEvaluator, Task
from ast_toolkit.policies.params import GaussianMLPPolicy, parameterisation
from ast_toolkit.traces import read_trace

from .test_campaign import _short
from .test_rl import _fly as fly_toy

torch.set_num_threads(1)
SPACE = parameterisation("gaussian_mlp", hidden=8)
# Small networks and few updates, short SR steps (the toy episodes are 40 frames).
TINY = {"episodes_per_generation": 2, "skills": 3, "learning_starts": 0, "critic_hidden": 32, "batch_size": 64,
        "max_updates_per_generation": 20, "sr_hidden": 32, "sr_features": 8, "sr_updates": 10, "sr_batch": 64,
        "sr_step_frames": 5, "sr_stride": 2, "target_candidates": 32}

# -- the successor representation on a tabular chain ----------------------------------------------

N_STATES, N_ACTIONS, GAMMA = 5, 2, 0.9
CHAIN = np.zeros((N_ACTIONS, N_STATES, N_STATES))  # P[a, s, s']: action 1 right, action 0 left, reflecting
for _s in range(N_STATES):
    CHAIN[1, _s, min(_s + 1, N_STATES - 1)] += 0.8
    CHAIN[1, _s, _s] += 0.2
    CHAIN[0, _s, max(_s - 1, 0)] += 0.7
    CHAIN[0, _s, _s] += 0.3
POLICIES = np.repeat(np.array([[0.2, 0.8], [0.7, 0.3]])[:, None, :], N_STATES, 1)  # pi_z(a | s): (K, S, A)
RHO = np.array([0.1, 0.15, 0.2, 0.25, 0.3])  # the marginal of s2 (not uniform: the ratio must divide by it)
EYE_S, EYE_A = torch.eye(N_STATES), torch.eye(N_ACTIONS)


class TabularSuccessor(nn.Module):
    """m(s1, a, s2, z) as a table (S, A, S, K): the paper's linear parameterisation on one-hot states."""

    def __init__(self, skills: int):
        super().__init__()
        self.table = nn.Parameter(torch.ones(N_STATES, N_ACTIONS, N_STATES, skills))

    def forward(self, s1, a, s2):
        return self.table[s1.argmax(1), a.argmax(1), s2.argmax(1)]


def closed_form(z: int, shift: int = 1, horizon: int = 400) -> np.ndarray:
    """(1 - gamma) sum_t gamma^t (P^pi)^(t + shift), the paper's M^pi for shift = 1."""
    p_pi = np.einsum("sa,ast->st", POLICIES[z], CHAIN)
    return (1 - GAMMA) * sum(GAMMA**t * np.linalg.matrix_power(p_pi, t + shift) for t in range(horizon))


def estimate(model: TabularSuccessor, z: int) -> np.ndarray:
    """sum_a pi_z(a | s1) m(s1, a, s2, z) rho(s2): the state-to-state SR the model implies, (S, S)."""
    table = model.table.detach().double().numpy()[..., z]
    return np.einsum("sa,sat->st", POLICIES[z], table) * RHO


@pytest.mark.parametrize("heads", ["every skill from every row", "each skill from its own rows"])
def test_the_td_fixed_point_is_the_closed_form_on_a_chain(heads):
    # The exact expected loss: every (z, s1, a1, s', a', s2) weighted by its probability, full-batch
    # gradient descent to the fixed point. Off-policy, a1 is uniform and each skill bootstraps on
    # its own a'; on-policy (LEADS), the rows of skill z are flown by pi_z and train its SR alone.
    k = len(POLICIES)
    off_policy = heads == "every skill from every row"
    if off_policy:
        rows = [(None, s, a, t, b, u) for s, a, t, b, u in itertools.product(
            range(N_STATES), range(N_ACTIONS), range(N_STATES), itertools.product(range(N_ACTIONS), repeat=k),
            range(N_STATES))]
        w = [1 / N_STATES / N_ACTIONS * CHAIN[a, s, t] * np.prod([POLICIES[z, t, b[z]] for z in range(k)]) * RHO[u]
             for _, s, a, t, b, u in rows]
    else:
        rows = list(itertools.product(range(k), range(N_STATES), range(N_ACTIONS), range(N_STATES),
                                      range(N_ACTIONS), range(N_STATES)))
        w = [1 / k / N_STATES * POLICIES[z, s, a] * CHAIN[a, s, t] * POLICIES[z, t, b] * RHO[u]
             for z, s, a, t, b, u in rows]
    col = lambda i: torch.tensor([r[i] for r in rows])  # noqa: E731
    s1, a1, s_next, a_next, s2 = EYE_S[col(1)], EYE_A[col(2)], EYE_S[col(3)], EYE_A[col(4)], EYE_S[col(5)]
    head_mask = None if off_policy else torch.eye(k)[col(0)]
    weight = torch.tensor(w, dtype=torch.float32)
    model = TabularSuccessor(k)
    opt = torch.optim.SGD(model.parameters(), lr=20.0)
    for _ in range(1500):
        loss = successor_td_loss(model, model, s1, a1, s_next, a_next, torch.ones(len(rows)), s2, GAMMA, weight,
                                 head_mask)
        opt.zero_grad()
        loss.backward()
        opt.step()
    for z in range(k):
        err = np.abs(estimate(model, z) - closed_form(z)).max()
        assert err < 1e-4, (z, err)  # measured: 8e-7 and 1.1e-6 (float32)
        # The test can fail: the series one step short, (1 - gamma) sum gamma^t (P^pi)^t, is 0.08 to 0.09 away.
        assert np.abs(estimate(model, z) - closed_form(z, shift=0)).max() > 0.05


def test_the_successor_learner_reaches_the_closed_form_from_samples():
    # The learner LEADS uses (Adam, Polyak target), on sampled minibatches of the chain.
    rng = np.random.default_rng(0)
    k, n = len(POLICIES), 512
    learner = SuccessorLearner(TabularSuccessor(k), lr=0.02, tau=0.05, gamma=GAMMA)
    draw = lambda p: (p.cumsum(1) > rng.random(len(p))[:, None]).argmax(1)  # noqa: E731
    for _ in range(2000):
        s, a = rng.integers(0, N_STATES, n), rng.integers(0, N_ACTIONS, n)
        s_next = draw(CHAIN[a, s])
        a_next = np.stack([draw(POLICIES[z, s_next]) for z in range(k)], 1)
        s2 = rng.choice(N_STATES, size=n, p=RHO)
        learner.update(EYE_S[s], EYE_A[a], EYE_S[s_next], EYE_A[a_next], torch.ones(n), EYE_S[s2])
    for z in range(k):
        err = np.abs(estimate(learner.model, z) - closed_form(z))
        assert err.max() < 0.04 and err.mean() < 0.01, err  # measured: max 0.021 / 0.012, mean 0.006 / 0.004
        assert np.abs(estimate(learner.model, z) - closed_form(z, shift=0)).max() > 0.05


# -- the skills and the LEADS reward on a toy problem ---------------------------------------------


def _fly(agent, frames=40, seed=0):
    """One generation on the RL tests' toy problem: reward -(a - 0.3)^2 per frame, terminal episodes."""
    return fly_toy(agent, frames, seed, target=0.3, terminated=True)


def test_a_skill_candidate_is_the_skill_conditioned_actor_as_a_plain_gaussian_mlp():
    agent = make_agent("leads", TINY, SPACE, 0)
    cands = agent.ask()
    assert [c.group for c in cands] == ["skill-0", "skill-0", "skill-1", "skill-1", "skill-2", "skill-2"]
    assert all(c.theta.shape == (SPACE.dim,) for c in cands)
    obs = np.random.default_rng(0).uniform(-1, 1, (20, OBS_DIM))
    for z in range(3):
        policy = GaussianMLPPolicy(fold_skill(agent.learner.actor, z), hidden=8, deterministic=True)
        with torch.no_grad():
            mean, _ = agent.learner.actor(torch.as_tensor(with_skill(obs, z, 3)))
        assert np.abs(np.array([policy.act(o) for o in obs]) - np.tanh(mean.numpy())).max() < 1e-5

    def closest_skills(params):
        """The smallest mean gap between two skills' mean actions at the same states."""
        a = make_agent("leads", params, SPACE, 0)
        acts = [np.array([GaussianMLPPolicy(a.actor_theta(z), hidden=8, deterministic=True).act(o) for o in obs])
                for z in range(3)]
        return min(np.abs(acts[i] - acts[j]).mean() for i, j in ((0, 1), (0, 2), (1, 2)))

    # skill_init_scale (5): the skills start further apart than at torch's scale (measured 0.087 and 0.014).
    assert closest_skills(TINY) > 3 * closest_skills({**TINY, "skill_init_scale": 1.0})


def test_the_novelty_is_the_talks_formula_term_by_term():
    # The fast path (anchors encoded once, psi per state) against the formula written out with the
    # SR network itself: m(s1, a_z, s, z) with a_z the skill's mean action at s1.
    agent = make_agent("leads", {**TINY, "skills": 4, "novelty_history": 2}, SPACE, 2)
    for _ in range(4):
        _fly(agent)
    k, rng = 4, np.random.default_rng(1)
    states = rng.uniform(-1, 1, (16, OBS_DIM)).astype(np.float32)
    skills = rng.integers(0, k, 16)
    start = np.repeat(agent.start[None], k, 0)
    anchors = _Anchors(agent._anchor(start), agent._anchor(agent.targets),
                       [(psi, anchor) for psi, anchor in agent.history])
    assert len(anchors.past) == 2  # the window: the last novelty_history SRs
    got = agent.novelty(states, skills, anchors)

    def m(s1, z, net=None):
        """m(s1, a_z(s1), s, z) for every state s, (16,)."""
        s1 = torch.as_tensor(np.repeat(s1[None], 16, 0))
        with torch.no_grad():
            a = agent._mean_action(s1.numpy(), z)
            if net is None:
                return agent.sr.model(s1, a, torch.as_tensor(states))[:, z].numpy()
            psi, anchor = net
            return torch.nn.functional.softplus(psi(torch.as_tensor(states)) @ anchor[z]).numpy()

    log = lambda x: np.log(np.maximum(x, 1e-4))  # noqa: E731
    s0 = agent.start
    for i, z in enumerate(skills):
        explore = log(m(s0, z)[i]) - log(sum(m(s0, zz, net)[i] for net in anchors.past for zz in range(k)))
        repulsion = sum(log(m(agent.targets[z], z)[i]) - log(m(agent.targets[zz], zz)[i])
                        for zz in range(k) if zz != z)
        skills_term = sum(log(m(s0, z)[i]) - log(m(s0, zz)[i]) for zz in range(k) if zz != z)
        assert got["u_explore"][i] == pytest.approx(explore, abs=1e-3)
        assert got["u_repulsion"][i] == pytest.approx(repulsion, abs=1e-3)
        assert got["u_skills"][i] == pytest.approx(skills_term, abs=1e-3)
        assert got["novelty"][i] == pytest.approx(explore + repulsion + skills_term, abs=1e-3)
    assert np.abs(got["u_repulsion"]).max() > 0.01 and np.abs(got["u_explore"]).max() > 0.01  # not all zero


def test_the_reward_logs_each_term_and_lambda_zero_is_the_attack_reward():
    agent = make_agent("leads", {**TINY, "lambda_leads": 0.5}, SPACE, 0)
    _fly(agent)
    _, m = _fly(agent)
    for key in ("r_attack", "r_mi", "u_explore", "u_repulsion", "u_skills", "novelty", "r_leads", "reward",
                "sr_loss", "mi_bound", "target_novelty", "fitness_skill2"):
        assert np.isfinite(m[f"leads/{key}"]), key
    assert m["leads/r_leads"] == pytest.approx(m["leads/r_mi"] + m["leads/novelty"], abs=1e-4)  # within the clamp
    assert m["leads/reward"] == pytest.approx(m["leads/r_attack"] + 0.5 * m["leads/r_leads"], abs=1e-4)
    assert m["leads/u_explore"] != 0.0 and m["leads/u_repulsion"] != 0.0 and m["leads/r_mi"] < 0.0
    quiet = make_agent("leads", {**TINY, "lambda_leads": 0.0}, SPACE, 0)
    _fly(quiet)
    _, mq = _fly(quiet)
    assert mq["leads/reward"] == mq["leads/r_attack"] and mq["leads/r_leads"] != 0.0


def test_checkpoints_round_trip_through_json_with_the_sr_its_history_and_the_targets():
    agent = make_agent("leads", TINY, SPACE, 1)
    for _ in range(3):
        _fly(agent)
    assert agent.history and agent.targets is not None
    state = json.loads(json.dumps(agent.state_dict()))  # JSON, nothing pickled
    restored = make_agent("leads", TINY, SPACE, 99)
    restored.load_state_dict(state)
    for _ in range(2):
        a, ma = _fly(agent)
        b, mb = _fly(restored)
        assert all(np.array_equal(x.theta, y.theta) for x, y in zip(a, b, strict=True))
        assert ma == mb
    assert np.array_equal(agent.targets, restored.targets)


# -- the real environment -------------------------------------------------------------------------

REAL = {"skills": 4, "episodes_per_generation": 2, "frame_stride": 1, "learning_starts": 0, "critic_hidden": 32,
        "batch_size": 64, "max_updates_per_generation": 200, "sr_hidden": 32, "sr_features": 8, "sr_updates": 100,
        "sr_batch": 128, "sr_step_frames": 20, "sr_gamma": 0.9, "sr_stride": 5, "target_candidates": 128}


def _skill_accuracy(episodes: list[tuple[np.ndarray, int]], per_skill: int) -> float:
    """Held-out accuracy of a logistic regression telling the skills from their states (17 columns).

    Leave one episode of every skill out, train on the others' frames, score the frames of the left
    out ones; the mean over the ``per_skill`` folds. Frames of one episode never sit on both sides.
    """
    scores = []
    for fold in range(per_skill):
        seen: dict[int, int] = {}
        train, test = [], []
        for obs, label in episodes:
            (test if seen.get(label, 0) == fold else train).append((obs, label))
            seen[label] = seen.get(label, 0) + 1
        x, y = np.concatenate([o for o, _ in train]), np.concatenate([np.full(len(o), lab) for o, lab in train])
        xt, yt = np.concatenate([o for o, _ in test]), np.concatenate([np.full(len(o), lab) for o, lab in test])
        clf = make_pipeline(StandardScaler(), LogisticRegression(max_iter=300)).fit(x, y)
        scores.append(clf.score(xt, yt))
    return float(np.mean(scores))


@pytest.mark.slow
def test_skills_stay_distinguishable_after_a_short_training_on_the_real_environment(tmp_path):
    # 6 s of the short approach, 4 skills, 8 generations (38,400 frames). Without the LEADS reward
    # the attack pulls the skills together: measured over campaign seeds 0-3, held-out accuracy
    # 0.14, 0.29, 0.23, 0.26 at lambda_leads = 0 and 0.18, 0.37, 0.33, 0.37 at 1 (chance 0.25);
    # 0.81, 0.67, 0.65, 0.92 at the default 3 (0.70, 0.75, 0.68, 0.58 at 10).
    sc = _short(agent="leads", episodes=8 * 8, params=REAL, hidden=8)
    sc = sc.with_updates({"episode.max_time_s": 6.0})
    evaluator = SerialEvaluator(sc)
    camp = Campaign.start(sc, tmp_path / "run", evaluator)
    camp.run()
    agent, k, per_skill = camp.agent, 4, 6
    specs = [agent.space.make(agent.actor_theta(i // per_skill)).spec() for i in range(k * per_skill)]
    tasks = [Task(i, episode_seed(777, i), spec, record_obs=True) for i, spec in enumerate(specs)]
    episodes = [(o.observations, i // per_skill) for i, o in enumerate(evaluator.map(tasks))]
    accuracy = _skill_accuracy(episodes, per_skill)
    # The same episodes with their skills shuffled among them: the classifier is at chance.
    perm = np.random.default_rng(0).permutation(len(episodes))
    control = _skill_accuracy([(episodes[i][0], episodes[j][1]) for i, j in enumerate(perm)], per_skill)
    assert accuracy > 0.5 and accuracy > control + 0.2, (accuracy, control)  # measured 0.81 against 0.39


def test_a_leads_campaign_from_a_scenario_file_keeps_a_trace_per_skill(tmp_path):
    scenario = tmp_path / "short.toml"
    sc = _short(episodes=6, hidden=8, params={}).with_updates({"episode.max_time_s": 3.0})
    scenario.write_text(sc.to_toml())
    out = tmp_path / "run"
    params = {"skills": 3, "learning_starts": 0, "critic_hidden": 16, "batch_size": 32,
              "max_updates_per_generation": 5, "sr_hidden": 16, "sr_features": 4, "sr_updates": 3, "sr_batch": 32,
              "sr_step_frames": 10, "sr_stride": 5}
    args = ["run", str(scenario), "--agent", "leads", "--budget", "6", "--workers", "1", "--out", str(out)]
    for key, value in params.items():
        args += ["--param", f"{key}={value}"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    info = json.loads((out / "run.json").read_text())
    assert info["status"] == "finished" and info["generations"] == 2 and info["policy"] == "gaussian_mlp"
    traces = [read_trace(p) for p in sorted((out / "traces").glob("*.mcap"))]
    groups = {t.extra_metadata.get("group") for t in traces}
    assert {"skill-0", "skill-1", "skill-2"} <= groups
    assert all(t.attacker == "leads" and t.policy_spec["kind"] == "gaussian_mlp" for t in traces)
    best = json.loads((out / "best.json").read_text())
    assert {b["group"] for b in best} == {"skill-0", "skill-1", "skill-2"}
    ckpt = json.loads((out / "checkpoint.json").read_text())
    assert set(ckpt["group_records"]) == {"skill-0", "skill-1", "skill-2"}
    gens = (out / "generations.csv").read_text()
    assert "leads/u_repulsion" in gens and "leads/fitness_skill2" in gens
    # A bad hyper-parameter is one message, exit code 2.
    bad = CliRunner().invoke(app, ["run", str(scenario), "--agent", "leads", "--param", "skills=1",
                                   "--out", str(tmp_path / "bad")])
    assert bad.exit_code == 2 and "campaign.params.skills" in bad.output and "Traceback" not in bad.output


def test_a_resumed_leads_campaign_ends_with_the_files_of_an_uninterrupted_one(tmp_path):
    params = {"skills": 2, "learning_starts": 0, "critic_hidden": 16, "batch_size": 32,
              "max_updates_per_generation": 5, "sr_hidden": 16, "sr_features": 4, "sr_updates": 3, "sr_batch": 32,
              "sr_step_frames": 10, "sr_stride": 5}
    sc = _short(agent="leads", episodes=6, params=params, hidden=8).with_updates({"episode.max_time_s": 3.0})
    Campaign.start(sc, tmp_path / "whole", SerialEvaluator(sc)).run()
    part = sc.with_updates({"campaign.episodes": 2})
    Campaign.start(part, tmp_path / "part", SerialEvaluator(part)).run()
    Campaign.resume(tmp_path / "part", {"campaign.episodes": 6}, SerialEvaluator(sc)).run()
    for name in ("episodes.csv", "best.json", "checkpoint.json"):
        assert (tmp_path / "whole" / name).read_text() == (tmp_path / "part" / name).read_text(), name
    whole = sorted(p.name for p in (tmp_path / "whole" / "traces").glob("*.mcap"))
    assert whole == sorted(p.name for p in (tmp_path / "part" / "traces").glob("*.mcap")) and len(whole) >= 2
