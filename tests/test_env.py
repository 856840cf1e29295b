import gymnasium as gym
import numpy as np
from gymnasium.utils.env_checker import check_env

import ast_toolkit.env  # noqa: F401  (registers the environment)
from ast_toolkit.env import ENV_ID
from ast_toolkit.env.landing import A320LandingEnv
from ast_toolkit.sim.attacks import Noise
from ast_toolkit.sim.core import rollout


def test_check_env_passes():
    check_env(gym.make(ENV_ID).unwrapped, skip_render_check=True)


def test_docstring_has_the_gymnasium_sections():
    doc = A320LandingEnv.__doc__
    for section in ("Description", "Action Space", "Observation Space", "Rewards", "Starting State",
                    "Episode End", "Arguments", "Version History"):
        assert f"## {section}" in doc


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


def test_env_and_rollout_share_one_core(scenario):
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
    assert info["episode"]["frames"] == ep.frames
