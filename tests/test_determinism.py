"""An episode is a function of (scenario, policy, seed) alone.

Whatever flew before it in the process, on whichever backend, and whatever other simulator shares
the process: with dispersion on (so every episode trims its own start), the same bits.
"""

import hashlib
import os
import subprocess
import sys

import gymnasium
import numpy as np
import pytest

import ast_toolkit.env  # noqa: F401  (registers the environment)
from ast_toolkit.env import ENV_ID
from ast_toolkit.evaluation.local import ProcessEvaluator, SerialEvaluator, Task
from ast_toolkit.policies import NOMINAL
from ast_toolkit.policies.attacks import Noise, Sine
from ast_toolkit.sim.core import LandingSim, rollout
from ast_toolkit.sim.replay import replay_trace
from ast_toolkit.traces import read_trace, write_trace

#: The issue's dispersion; short episodes (the dependence on history showed from frame 0).
DISPERSED = {"dispersion.h_sd_ft": 50.0, "dispersion.vc_sd_kts": 3.0, "episode.max_time_s": 4.0}


@pytest.fixture(scope="module")
def dispersed(scenario):
    return scenario.with_updates(DISPERSED)


_FRESH = """
import hashlib, sys
from ast_toolkit.policies import NOMINAL
from ast_toolkit.scenario import scenario_from_dict
from ast_toolkit.sim.core import rollout
import json
ep = rollout(NOMINAL, scenario_from_dict(json.loads(sys.argv[1])), 3)
sys.stdout.write(hashlib.sha256(ep.data.tobytes()).hexdigest())
"""


def test_a_dispersed_episode_after_others_is_the_one_a_fresh_process_flies(dispersed, tmp_path):
    import json

    rollout(Noise(), dispersed, 5)
    rollout(NOMINAL, dispersed, 8)
    rollout(Sine(), dispersed, 11)
    ep = rollout(NOMINAL, dispersed, 3)
    assert ep.frames == 400 and ep["h_agl_ft"][0] != dispersed.aircraft.h_agl_ft  # dispersed indeed
    done = subprocess.run(
        [sys.executable, "-c", _FRESH, json.dumps(dispersed.to_dict())], capture_output=True, text=True,
        cwd=tmp_path, env=os.environ, check=True,
    )
    assert done.stdout == hashlib.sha256(ep.data.tobytes()).hexdigest()


def _tasks() -> list[Task]:
    return [Task(i, 100 + i, (Noise() if i % 2 else NOMINAL).spec()) for i in range(6)]


def _assert_same(outcomes, reference):
    assert [o.index for o in outcomes] == [o.index for o in reference]
    for a, b in zip(outcomes, reference, strict=True):
        assert a.error is None, a.error
        assert np.array_equal(a.episode.data, b.episode.data), a.index


@pytest.mark.slow
def test_one_and_two_workers_fly_the_episodes_of_the_serial_backend(dispersed):
    reference = SerialEvaluator(dispersed).map(_tasks())
    assert len({o.episode["vc_kts"][0] for o in reference}) == 6  # six different starts
    for workers in (1, 2):
        ev = ProcessEvaluator(dispersed, workers=workers)
        try:
            _assert_same(ev.map(_tasks()), reference)
        finally:
            ev.close()


@pytest.mark.slow
def test_ray_actors_fly_the_episodes_of_the_serial_backend(dispersed):
    from ast_toolkit.evaluation.ray import RayEvaluator

    reference = SerialEvaluator(dispersed).map(_tasks())
    ev = RayEvaluator(dispersed, workers=2)
    try:
        _assert_same(ev.map(_tasks()), reference)
    finally:
        ev.close()


def test_a_trace_of_a_dispersed_episode_replays_exactly(dispersed, tmp_path):
    rollout(Sine(), dispersed, 13)  # the recording is not the process's first episode
    ep = rollout(Noise(), dispersed, 21)
    path = write_trace(tmp_path / "dispersed.mcap", ep, dispersed, Noise(), seed=21)
    rollout(NOMINAL, dispersed, 4)  # other episodes between recording and replay
    rollout(Noise(), dispersed, 9)
    result = replay_trace(read_trace(path))
    assert result.identical, [str(d) for d in result.differences]
    # And in a fresh process, as `ast-toolkit replay` flies it.
    done = subprocess.run([sys.executable, "-c", "from ast_toolkit.cli import app; app()", "replay", str(path)],
                          capture_output=True, text=True, env=os.environ)
    assert done.returncode == 0, done.stdout + done.stderr


def _fly_env(env, seed: int, frames: int, actions: np.ndarray):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for k in range(frames):
        obs, reward, *_ = env.step(actions[k])
        out.append(np.append(obs, reward))
    return out


def test_two_environments_stepped_alternately_fly_as_each_alone(dispersed):
    frames = 300
    actions = (np.random.default_rng(0).uniform(-1.0, 1.0, (frames, 2)) * (0.3, 1.0)).astype(np.float32)
    alone = []
    for seed in (1, 2):
        env = gymnasium.make(ENV_ID, scenario=dispersed)
        alone.append(_fly_env(env, seed, frames, actions))
        env.close()
    a, b = gymnasium.make(ENV_ID, scenario=dispersed), gymnasium.make(ENV_ID, scenario=dispersed)
    together = [[a.reset(seed=1)[0]], [b.reset(seed=2)[0]]]
    for k in range(frames):
        for env, rec in ((a, together[0]), (b, together[1])):
            obs, reward, *_ = env.step(actions[k])
            rec.append(np.append(obs, reward))
    for one, two in zip(alone, together, strict=True):
        assert np.array_equal(np.array(one[1:]), np.array(two[1:]))
    assert not np.array_equal(np.array(together[0][1:]), np.array(together[1][1:]))  # two flights


def test_an_environment_stepped_between_rollouts_flies_as_alone(dispersed):
    frames = 200
    actions = (np.random.default_rng(1).uniform(-1.0, 1.0, (frames, 2)) * (0.3, 1.0)).astype(np.float32)
    alone = _fly_env(gymnasium.make(ENV_ID, scenario=dispersed), 7, frames, actions)
    before = rollout(Noise(), dispersed, 5)
    env = gymnasium.make(ENV_ID, scenario=dispersed)
    mixed = [env.reset(seed=7)[0]]
    for k in range(frames):
        if k in (50, 150):
            assert np.array_equal(rollout(Noise(), dispersed, 5).data, before.data)
        obs, reward, *_ = env.step(actions[k])
        mixed.append(np.append(obs, reward))
    assert np.array_equal(np.array(alone[1:]), np.array(mixed[1:]))


def test_every_simulator_owns_its_aircraft(dispersed):
    one, two = LandingSim(dispersed), LandingSim(dispersed)
    one.reset(0)
    two.reset(0)
    assert one.aircraft is not two.aircraft and one.aircraft.fdm is not two.aircraft.fdm
