"""The environment as the ecosystem's clients use it: Gymnasium's wrappers and vector environments,
SB3's Monitor and SubprocVecEnv, and registration seen from fresh interpreters."""

import json
import os
import subprocess
import sys
import textwrap

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.wrappers import NormalizeObservation, RecordEpisodeStatistics, TimeLimit
from stable_baselines3.common.monitor import Monitor

from ast_toolkit import ENV_ID
from ast_toolkit.scenario import scenario_from_dict

from .conftest import ROOT

_ENV = dict(os.environ, PYTHONPATH=str(ROOT))  # this tree first, as in the tests
FRAMES = 30  # episode.max_time_s = 0.3 s: the environment truncates the episode itself


def _scenario(max_time_s=FRAMES * 0.01):
    return scenario_from_dict({"name": "short", "aircraft": {"h_agl_ft": 200.0},
                               "episode": {"max_time_s": max_time_s}})


def _action(k):
    return np.array([0.2 if k % 2 else -0.2, 0.0], np.float32)  # d stays under the threshold


def _run_to_end(env):
    env.reset(seed=0)
    total, k = 0.0, 0
    while True:
        _, r, term, trunc, info = env.step(_action(k))
        total += r
        k += 1
        if term or trunc:
            return k, total, term, trunc, info


def test_record_episode_statistics_time_limit_and_normalize_observation_keep_our_summary():
    env = RecordEpisodeStatistics(TimeLimit(NormalizeObservation(gym.make(ENV_ID, scenario=_scenario())),
                                            max_episode_steps=1000))
    for _ in range(2):  # RecordEpisodeStatistics raised at the end of each episode the env ended itself
        steps, total, term, trunc, info = _run_to_end(env)
        assert (steps, term, trunc) == (FRAMES, False, True)
        assert info["episode"]["l"] == FRAMES and np.isclose(info["episode"]["r"], total)
        assert info["ast_toolkit"]["frames"] == FRAMES and np.isclose(info["ast_toolkit"]["return"], total)
        assert info["ast_toolkit"]["end_reason"] == "time_limit" and info["ast_toolkit"]["oracles"] == {}


def test_time_limit_shorter_than_the_scenario_truncates_without_a_summary():
    env = RecordEpisodeStatistics(TimeLimit(gym.make(ENV_ID, scenario=_scenario()), max_episode_steps=10))
    steps, total, term, trunc, info = _run_to_end(env)
    assert (steps, term, trunc, info["episode"]["l"]) == (10, False, True, 10)
    assert "ast_toolkit" not in info  # the environment did not end this episode


def test_sb3_monitor_keeps_its_episode_and_our_summary():
    env = Monitor(gym.make(ENV_ID, scenario=_scenario()))
    steps, total, term, trunc, info = _run_to_end(env)
    assert info["episode"]["l"] == steps == FRAMES and np.isclose(info["episode"]["r"], total, atol=1e-5)
    assert info["ast_toolkit"]["frames"] == FRAMES and np.isclose(info["ast_toolkit"]["return"], total)


def test_a_sync_vector_env_of_two_stacks_the_summaries():
    lengths = (FRAMES, FRAMES + 5)
    vec = gym.wrappers.vector.RecordEpisodeStatistics(gym.vector.SyncVectorEnv(
        [lambda n=n: gym.make(ENV_ID, scenario=_scenario(n * 0.01)) for n in lengths]))
    vec.reset(seed=0)
    ended = {}
    for k in range(max(lengths)):
        _, _, term, trunc, info = vec.step(np.stack([_action(k)] * 2))
        for i in np.nonzero(term | trunc)[0]:
            assert info["_ast_toolkit"][i] and info["_episode"][i]
            ended[int(i)] = (k + 1, int(info["ast_toolkit"]["frames"][i]), int(info["episode"]["l"][i]),
                             str(info["ast_toolkit"]["end_reason"][i]))
        if k + 1 == FRAMES:  # only the first environment ends here: the second's entries are masked out
            assert list(info["_ast_toolkit"]) == [True, False]
    assert ended == {i: (n, n, n, "time_limit") for i, n in enumerate(lengths)}


def _python(code, cwd):
    """Run ``code`` in a fresh interpreter (this tree first on the path); its last stdout line as JSON."""
    out = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], cwd=cwd, capture_output=True, text=True,
                         env=_ENV, timeout=300)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_import_ast_toolkit_registers_the_env_without_importing_it_or_jsbsim(tmp_path):
    got = _python("""
        import json, sys
        import gymnasium
        import ast_toolkit
        before = sorted(m for m in ("jsbsim", "ast_toolkit.env", "ast_toolkit.env.landing") if m in sys.modules)
        env = gymnasium.make("ast_toolkit/A320LandingCOMMON-v0")
        env.reset(seed=0)
        print(json.dumps({"before": before, "after": "jsbsim" in sys.modules, "id": env.spec.id}))
    """, tmp_path)
    assert got == {"before": [], "after": True, "id": ENV_ID}


def test_the_module_prefixed_id_needs_no_import(tmp_path):
    got = _python("""
        import json
        import gymnasium
        env = gymnasium.make("ast_toolkit:ast_toolkit/A320LandingCOMMON-v0")
        obs, info = env.reset(seed=0)
        print(json.dumps({"id": env.spec.id, "obs": list(env.observation_space.shape)}))
    """, tmp_path)
    assert got == {"id": ENV_ID, "obs": [17]}


@pytest.mark.slow
def test_sb3_subproc_vec_env_needs_only_import_ast_toolkit(tmp_path):
    # Spawned workers re-import this script's top level only: ``import ast_toolkit`` registers the id there.
    (tmp_path / "short.toml").write_text(f"[aircraft]\nh_agl_ft = 200.0\n[episode]\nmax_time_s = {FRAMES * 0.01}\n")
    script = tmp_path / "train.py"
    script.write_text(textwrap.dedent(f"""
        import json

        import numpy as np
        from stable_baselines3.common.env_util import make_vec_env
        from stable_baselines3.common.vec_env import SubprocVecEnv

        import ast_toolkit

        if __name__ == "__main__":
            vec = make_vec_env(ast_toolkit.ENV_ID, n_envs=2, seed=0, env_kwargs={{"scenario": "short.toml"}},
                               vec_env_cls=SubprocVecEnv, vec_env_kwargs={{"start_method": "spawn"}})
            vec.reset()
            for k in range({FRAMES}):
                _, _, dones, infos = vec.step(np.zeros((2, 2), np.float32))
            vec.close()
            print(json.dumps({{"dones": dones.tolist(),
                              "frames": [i["ast_toolkit"]["frames"] for i in infos],
                              "lengths": [i["episode"]["l"] for i in infos]}}))
    """))
    out = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True,
                         env=_ENV, timeout=300)
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got == {"dones": [True, True], "frames": [FRAMES, FRAMES], "lengths": [FRAMES, FRAMES]}
