"""The torch attackers' one checkpoint codec: exact round trips, and an older version's checkpoint
refused with one clear message."""

import json

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from ast_toolkit.agents.torch_codec import (
    OlderCheckpointError,
    adam_state,
    array_state,
    generator_state,
    load_adam_state,
    load_array,
    load_generator_state,
    load_module_state,
    module_state,
)
from ast_toolkit.campaign import Campaign
from ast_toolkit.cli import app
from ast_toolkit.evaluation.local import SerialEvaluator

from .test_campaign import _short
from .test_rl import SAC_KEYS, TINY


@pytest.mark.parametrize("dtype", [np.float32, np.float64, np.uint8, np.int64])
def test_an_array_round_trips_through_json_bit_for_bit_in_its_own_dtype(dtype):
    arr = (np.random.default_rng(0).standard_normal((3, 4)) * 100).astype(dtype)
    back = load_array(json.loads(json.dumps(array_state(arr))))
    assert back.dtype == arr.dtype and back.shape == (3, 4) and back.tobytes() == arr.tobytes()
    back[0, 0] = 1  # a writable copy


def test_a_module_its_adam_and_a_generator_round_trip_exactly():
    torch.manual_seed(0)
    net = torch.nn.Linear(3, 2).double()
    opt = torch.optim.Adam(net.parameters(), lr=1e-2)
    net(torch.ones(1, 3, dtype=torch.float64)).sum().backward()
    opt.step()
    gen = torch.Generator().manual_seed(5)
    torch.randn(4, generator=gen)
    state = json.loads(json.dumps({"net": module_state(net), "adam": adam_state(opt), "gen": generator_state(gen)}))
    net2 = torch.nn.Linear(3, 2).double()
    opt2 = torch.optim.Adam(net2.parameters(), lr=1e-2)
    load_module_state(net2, state["net"])
    load_adam_state(opt2, state["adam"])
    gen2 = torch.Generator()
    load_generator_state(gen2, state["gen"])
    assert all(torch.equal(a, b) for a, b in zip(net.state_dict().values(), net2.state_dict().values(), strict=True))
    for a, b in zip(opt.state_dict()["state"].values(), opt2.state_dict()["state"].values(), strict=True):
        assert torch.equal(a["exp_avg"], b["exp_avg"]) and torch.equal(a["exp_avg_sq"], b["exp_avg_sq"])
    assert torch.equal(torch.randn(8, generator=gen), torch.randn(8, generator=gen2))


@pytest.mark.parametrize("old", [
    {"shape": [2], "data": "AACAPwAAAEA="},  # SAC's tensors: float32 base64, no dtype
    [[0.5, 1.0], [2.0, 3.0]],  # curiosity_es's: nested lists
    "AACAPwAAAEA=",  # SAC's replay buffer: bare base64
    [12, 0, 0, 0],  # a generator's state as a list
])
def test_an_older_versions_state_is_refused_with_one_clear_message(old):
    with pytest.raises(OlderCheckpointError, match="written by an older version"):
        load_array(old)


@pytest.mark.slow
def test_resume_of_a_checkpoint_written_by_the_old_codec_is_one_error_line(tmp_path):
    params = {k: v for k, v in TINY.items() if k in SAC_KEYS}
    sc = _short(agent="sac", episodes=4, params=params, hidden=8)
    run_dir = tmp_path / "r"
    Campaign.start(sc, run_dir, SerialEvaluator(sc)).run()
    ckpt_path = run_dir / "checkpoint.json"
    ckpt = json.loads(ckpt_path.read_text())
    learner = ckpt["agent"]["agent"]["learner"]
    learner["actor"] = {k: {"shape": v["shape"], "data": v["data"]} for k, v in learner["actor"].items()}
    ckpt_path.write_text(json.dumps(ckpt))
    result = CliRunner().invoke(app, ["run", "--resume", str(run_dir), "--budget", "6", "--backend", "serial"])
    assert result.exit_code == 2, result.output
    assert "written by an older version" in result.stderr and "Traceback" not in result.output
    assert "corrupt" not in result.stderr  # an old format, said plainly
