"""The gymnasium environment: the checkers, its docstring, determinism, its summary, bad actions and
its rgb_array render, all against the real JSBSim."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.wrappers import RenderCollection
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from ast_toolkit import ENV_ID
from ast_toolkit.env.landing import A320LandingEnv
from ast_toolkit.policies.attacks import BangBang, Noise
from ast_toolkit.scenario import Scenario, scenario_from_dict
from ast_toolkit.sim.core import rollout

# A 200 ft approach (about 15 s to touchdown) keeps the episodes short.
SHORT = scenario_from_dict({"name": "short", "aircraft": {"h_agl_ft": 200.0}})


def test_check_env_passes_with_the_render():
    check_env(gym.make(ENV_ID, scenario=SHORT, render_mode="rgb_array").unwrapped, skip_render_check=False)


def test_sb3_check_env_passes_without_warnings(recwarn):
    sb3_check_env(A320LandingEnv(SHORT), warn=True)
    assert [str(w.message) for w in recwarn if issubclass(w.category, UserWarning)] == []  # the checker's advice


def test_docstring_has_the_gymnasium_sections():
    doc = A320LandingEnv.__doc__
    for section in ("Description", "Action Space", "Observation Space", "Rewards", "Starting State",
                    "Episode End", "Arguments", "Version History"):
        assert f"## {section}" in doc
    assert 'info["ast_toolkit"]' in doc and "reset(seed=s)" in doc and '"rgb_array"' in doc


def _fly(env, seed, n):
    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(0)
    out = [obs]
    for _ in range(n):
        obs, r, term, trunc, info = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
        out.append(np.append(obs, r))
        if term or trunc:
            break
    return out


def test_same_seed_same_trajectory():
    env = gym.make(ENV_ID, scenario="scenarios/a320_landing.toml")
    a = _fly(env, 123, 300)
    _fly(env, 5, 50)
    b = _fly(env, 123, 300)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


def test_reset_seed_draws_only_the_dispersion():
    # No [dispersion]: the seed changes nothing; with it, the start height and airspeed.
    env = A320LandingEnv(SHORT)
    obs1, info1 = env.reset(seed=1)
    obs2, info2 = env.reset(seed=2)
    assert info1["episode_seed"] != info2["episode_seed"]
    assert np.array_equal(obs1, obs2)
    dispersed = A320LandingEnv(scenario_from_dict({"name": "d", "aircraft": {"h_agl_ft": 1000.0},
                                                   "dispersion": {"h_sd_ft": 50.0, "vc_sd_kts": 3.0}}))
    d1, _ = dispersed.reset(seed=1)
    d2, _ = dispersed.reset(seed=2)
    d1_again, _ = dispersed.reset(seed=1)
    assert np.array_equal(d1, d1_again)
    assert abs(d1[0] - d2[0]) * 1000.0 > 0.1 and abs(d1[2] - d2[2]) * 150.0 > 0.01  # h ft, vc kt


def test_env_and_rollout_give_the_same_episode(scenario):
    # The same actions through the gymnasium shell and through rollout give the same rewards.
    env = A320LandingEnv(scenario)
    obs, info = env.reset(seed=0)
    policy = Noise()
    policy.reset(np.random.default_rng([info["episode_seed"], 1]))
    rewards = []
    while True:
        obs, r, term, trunc, info = env.step(policy.act(obs))
        rewards.append(r)
        if term or trunc:
            break
    ep = rollout(Noise(), scenario, env.sim.seed)
    assert np.array_equal(np.array(rewards), ep["d_deg"])
    assert info["ast_toolkit"]["frames"] == ep.frames


def test_the_summary_is_under_its_own_key_with_only_the_oracles_that_fired():
    env = A320LandingEnv(SHORT)
    obs, info = env.reset(seed=0)
    policy = BangBang()
    policy.reset(np.random.default_rng([info["episode_seed"], 1]))
    while True:
        obs, r, term, trunc, info = env.step(policy.act(obs))
        if term or trunc:
            break
    ep = rollout(BangBang(), SHORT, env.sim.seed)
    summary = info["ast_toolkit"]
    assert "episode" not in info
    assert list(summary["oracles"]) == [k for k, v in ep.oracles.items() if v is not None] == ["monitor_trip"]
    assert summary["oracles"]["monitor_trip"] == ep.oracles["monitor_trip"].as_dict()
    assert "touchdown" not in summary  # it tripped in the air
    assert (summary["frames"], summary["end_reason"], summary["return"]) == (ep.frames, "trip", ep.total_return)


@pytest.mark.parametrize(("action", "message"), [
    ([np.nan, 0.0], r"action\[0\] \(u\) must be finite, got nan"),
    ([0.0, np.inf], r"action\[1\] \(delay\) must be finite, got inf"),
    ([0.0, -np.inf], r"action\[1\] \(delay\) must be finite, got -inf"),
    ([0.0, 0.0, 0.0], r"shape \(2,\) \(u, delay\), got shape \(3,\)"),
    ([[0.0, 0.0]], r"shape \(2,\) \(u, delay\), got shape \(1, 2\)"),
    (0.5, r"shape \(2,\) \(u, delay\), got shape \(\)"),
])
def test_a_bad_action_raises_and_leaves_the_episode_as_it_was(action, message):
    env = A320LandingEnv(SHORT)
    env.reset(seed=0)
    env.step(np.zeros(2, np.float32))
    with pytest.raises(ValueError, match=message):
        env.step(np.asarray(action))
    assert env.sim.frame == 1
    env.step(np.zeros(2, np.float32))
    assert env.sim.frame == 2


def test_render_is_a_strip_chart_that_follows_d():
    env = RenderCollection(gym.make(ENV_ID, scenario=SHORT, render_mode="rgb_array"))
    env.reset(seed=0)
    d = []
    for k in range(12):  # d stays 0 with no MON delay, then opens up under a bang-bang at full delay
        u = 0.0 if k < 6 else (1.0 if k % 2 else -1.0)
        _, r, _, _, _ = env.step(np.array([u, -1.0 if k < 6 else 1.0], np.float32))
        d.append(r)
    frames = env.render()
    assert len(frames) == 13  # the reset's and one per step
    assert all(f.shape == (480, 640, 3) and f.dtype == np.uint8 for f in frames)
    assert max(d[:6]) == 0.0 and min(d[7:]) > 1.0
    # The d line (red, in the plotted part of the d panel, left of the legend) sits on the zero line
    # while d is 0 and climbs well above it once d opens up.
    def top_of_d_line_px(frame):
        rgb = frame[:170, 60:400].astype(int)
        rows = np.nonzero(((rgb[..., 0] > 180) & (rgb[..., 1] < 90) & (rgb[..., 2] < 90)).any(axis=1))[0]
        return rows.min()
    assert top_of_d_line_px(frames[12]) < top_of_d_line_px(frames[6]) - 50
    assert len(np.unique(frames[12].reshape(-1, 3), axis=0)) > 10
    again = env.unwrapped.render()
    assert np.array_equal(again, frames[12])  # a render is a function of the episode so far


def test_an_untrimmable_dispersed_start_ends_at_the_first_step_as_an_invalid_episode():
    # 134 kt +- 5 kt: starts drawn below about 133 kt (the default fuel's trim limit) cannot trim.
    sc = Scenario().with_updates({"aircraft.vc_kts": 134.0, "dispersion.vc_sd_kts": 5.0})
    env = A320LandingEnv(scenario=sc)
    for seed in range(40):
        obs, _ = env.reset(seed=seed)
        if env.sim.done:
            break
    else:
        raise AssertionError("no seed in 0..39 drew an untrimmable start")
    obs2, reward, terminated, truncated, info = env.step(np.zeros(2))
    assert terminated and not truncated and reward == 0.0
    np.testing.assert_array_equal(obs2, obs)
    summary = info["ast_toolkit"]
    assert summary["valid"] is False and summary["invalid_reason"] == "untrimmable"
    assert summary["frames"] == 0
    assert [e["kind"] for e in info["events"]] == ["sim_fault"]
