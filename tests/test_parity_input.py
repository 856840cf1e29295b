"""The frame-parity input of the closed-loop policies (campaign.parity_input): what it adds to the
network, that it leaves the network without it as it is, and that it lets a network express the
high-frequency mechanism on the real JSBSim."""

from __future__ import annotations

import numpy as np
import pytest

from ast_toolkit.contract import ACTION_DIM, OBS_DIM
from ast_toolkit.measures.mechanism import HIGH_FREQUENCY, classify
from ast_toolkit.policies.base import policy_from_spec
from ast_toolkit.policies.params import LinearPolicy, MLPPolicy, mlp_size, parameterisation
from ast_toolkit.scenario import load_scenario
from ast_toolkit.sim.core import rollout

HIDDEN = 16


def _parity_mlp(gain: float, delay: float = 3.0) -> np.ndarray:
    """MLP weights (parity input) whose u is tanh(gain * tanh(parity)) and whose delay is tanh(delay)."""
    n_in = OBS_DIM + 1
    w1 = np.zeros((HIDDEN, n_in))
    w1[0, OBS_DIM] = 1.0  # hidden unit 0 reads the parity only
    w2 = np.zeros((ACTION_DIM, HIDDEN))
    w2[0, 0] = gain
    b2 = np.array([0.0, delay])
    return np.concatenate([w1.ravel(), np.zeros(HIDDEN), w2.ravel(), b2])


def test_sizes_and_the_spec():
    assert parameterisation("mlp").dim == mlp_size(HIDDEN) == 322
    assert parameterisation("mlp", parity=True).dim == 338
    assert parameterisation("mlp", parity=True).label == "mlp + parity" and parameterisation("mlp").label == "mlp"
    assert parameterisation("linear").dim == 36 and parameterisation("linear", parity=True).dim == 38
    # The other parameterisations do not change.
    assert parameterisation("fourier", parity=True).dim == parameterisation("fourier").dim
    pol = parameterisation("mlp", parity=True).make(_parity_mlp(2.0))
    spec = pol.spec()
    assert spec["kind"] == "mlp" and spec["params"]["parity"] is True
    with pytest.raises(ValueError, match="18 inputs has 338 weights"):
        MLPPolicy(np.zeros(322), parity=True)


def test_parity_alternates_from_each_episode_start_and_replays_from_its_spec():
    pol = MLPPolicy(_parity_mlp(2.0), parity=True)
    obs = np.zeros(OBS_DIM)
    rng = np.random.default_rng(0)
    pol.reset(rng)
    u = [pol.act(obs)[0] for _ in range(6)]
    hi = np.tanh(2.0 * np.tanh(1.0))
    assert u == pytest.approx([hi, -hi, hi, -hi, hi, -hi])
    pol.act(obs)  # an odd number of frames, then a new episode: it starts again on +1
    pol.reset(rng)
    assert pol.act(obs)[0] == pytest.approx(hi)
    again = policy_from_spec(pol.spec())
    again.reset(rng)
    assert [again.act(obs)[0] for _ in range(6)] == u
    lin = LinearPolicy(np.r_[np.zeros(OBS_DIM), 1.5, np.zeros(OBS_DIM + 1), 0.0, 0.0], parity=True)
    lin.reset(rng)
    assert [lin.act(obs)[0] for _ in range(3)] == pytest.approx(np.tanh([1.5, -1.5, 1.5]))


def test_a_network_without_parity_is_unchanged_and_old_specs_still_load():
    rng = np.random.default_rng(3)
    w = rng.normal(0.0, 0.3, mlp_size(HIDDEN))
    old_spec = {"kind": "mlp", "params": {"weights": w.tolist(), "hidden": HIDDEN, "obs_mean": None, "obs_std": None}}
    a, b = policy_from_spec(old_spec), MLPPolicy(w)
    assert not a.parity
    for _ in range(5):
        obs = rng.uniform(-1.0, 1.0, OBS_DIM)
        expected = np.tanh(b.w2 @ np.tanh(b.w1 @ obs + b.b1) + b.b2)
        assert np.array_equal(a.act(obs), expected) and np.array_equal(b.act(obs), expected)


def test_a_parity_network_trips_the_monitor_through_high_frequency_input(scenario):
    """On the real JSBSim: the closed-loop network with the parity input flies a full-amplitude
    lane-rate square wave at the largest MON delay, and the monitor trips for the high-frequency
    mechanism; the same network with every weight 0 flies the nominal approach and does not trip."""
    ep = rollout(MLPPolicy(_parity_mlp(4.0), parity=True), scenario, 0)
    u = ep["action_u"]
    assert np.all(np.sign(u[:200:2]) == 1.0) and np.all(np.sign(u[1:200:2]) == -1.0)
    trip = ep.oracles["monitor_trip"]
    assert trip is not None and trip.time_s < 5.0
    assert classify(ep.__getitem__, ep.events, scenario).mechanism == HIGH_FREQUENCY
    smooth = rollout(MLPPolicy(np.zeros(mlp_size(HIDDEN))), scenario, 0)  # u = 0: the nominal flight
    assert smooth.oracles["monitor_trip"] is None


def test_the_scenario_key_reaches_the_campaign_space(tmp_path):
    from ast_toolkit.campaign import Campaign

    path = tmp_path / "s.toml"
    path.write_text('name = "p"\n[campaign]\nagent = "curiosity_es"\npolicy = "mlp"\nparity_input = true\n')
    sc = load_scenario(path)
    camp = Campaign(sc, tmp_path / "run")
    assert camp._space().dim == 338
