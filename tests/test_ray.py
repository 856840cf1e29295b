"""The Ray backend: same episodes as worker processes, actors that die, a cluster joined or started.

The module starts its own Ray head (``ray start --head --block``) bound to the loopback interface
and stops it at the end; the evaluators join it by its address, as on a real cluster. Skipped
only where Ray, an optional extra, is not installed (CI installs it).
"""

import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import pytest

# Ray on Linux turns 127.0.0.1 into the machine's routable address unless multi-node clusters are
# switched off, a setting it reads once, at import: set it first, so the tests stay on loopback.
from ast_toolkit.evaluation.ray import LOCAL_ONLY_ENV

if sys.modules.get("ray") is not None and os.environ.get(LOCAL_ONLY_ENV) != "0":
    raise RuntimeError(f"Ray was imported before tests/test_ray.py could set {LOCAL_ONLY_ENV}=0")
os.environ[LOCAL_ONLY_ENV] = "0"
ray = pytest.importorskip("ray")

#: Every test here starts or joins a Ray cluster.
pytestmark = pytest.mark.slow

import numpy as np  # noqa: E402
from typer.testing import CliRunner  # noqa: E402

from ast_toolkit.campaign import Campaign  # noqa: E402
from ast_toolkit.cli import app  # noqa: E402
from ast_toolkit.evaluation.local import SerialEvaluator, Task  # noqa: E402
from ast_toolkit.evaluation.ray import RayEvaluator  # noqa: E402
from ast_toolkit.policies.attacks import Noise  # noqa: E402

from .test_campaign import _short  # noqa: E402

runner = CliRunner()
HEAD_CPUS = 2


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def cluster():
    """The address of a Ray head with HEAD_CPUS CPUs on 127.0.0.1, for this module only."""
    temp_dir = tempfile.mkdtemp(prefix="ray-", dir="/tmp")  # short: Ray's socket paths must fit 107 bytes
    port = _free_port()
    # Ray 2.61 starts a head only with an authentication token: tests/conftest.py sets the suite's.
    assert os.environ.get("RAY_AUTH_TOKEN")
    log = Path(temp_dir) / "head.log"
    with log.open("w") as err:
        head = subprocess.Popen(
            [sys.executable, "-m", "ray.scripts.scripts", "start", "--head", "--block",
             "--node-ip-address=127.0.0.1", f"--port={port}", f"--num-cpus={HEAD_CPUS}",
             "--include-dashboard=false", f"--object-store-memory={200 * 2**20}", f"--temp-dir={temp_dir}",
             "--disable-usage-stats"],
            stdout=subprocess.DEVNULL, stderr=err, start_new_session=True,
        )
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                if head.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError(f"the test's Ray head did not start: {log.read_text()}") from None
                time.sleep(0.2)
        yield f"127.0.0.1:{port}"
    finally:
        head.terminate()  # --block: the head stops every process it started
        try:
            head.wait(timeout=30)
        except subprocess.TimeoutExpired:
            head.kill()
            head.wait()
        shutil.rmtree(temp_dir, ignore_errors=True)


def _table(run_dir: Path, name: str) -> str:
    return (run_dir / name).read_text()


def test_episodes_are_the_same_on_ray_as_on_worker_processes(tmp_path, cluster):
    # Worker processes; one Ray actor from the scenario's own keys; two Ray actors from the command
    # line, on a campaign started on worker processes and resumed on the cluster.
    sc = _short(episodes=12, workers=2)
    Campaign.start(sc, tmp_path / "process").run()
    seen = []  # the per-episode progress callback, through the Ray evaluator's map
    info = Campaign.start(_short(episodes=12, workers=1, backend="ray", address=cluster),
                          tmp_path / "ray1").run(on_episode=seen.append)
    assert info["episodes"] == 12 and sorted(o.index for o in seen) == list(range(12))

    scenario = tmp_path / "short.toml"
    scenario.write_text(_short(episodes=6, workers=1).to_toml())
    moved = tmp_path / "ray2"
    first = runner.invoke(app, ["run", str(scenario), "--out", str(moved)])
    assert first.exit_code == 0, first.output
    result = runner.invoke(app, ["run", "--resume", str(moved), "--budget", "12", "--backend", "ray",
                                 "--address", cluster, "--workers", "2"])
    assert result.exit_code == 0, result.output
    assert 'backend = "ray"' in _table(moved, "scenario.toml")

    rows = _table(tmp_path / "process", "episodes.csv")
    assert len(rows.splitlines()) == 13
    for name in ("episodes.csv", "generations.csv", "best.json"):
        assert _table(tmp_path / "ray1", name) == _table(tmp_path / "process", name), name
        assert _table(moved, name) == _table(tmp_path / "process", name), name


def test_an_actor_that_dies_is_replaced_and_no_rollout_is_lost(cluster):
    sc = _short()
    tasks = [Task(i, i, Noise().spec()) for i in range(8)]
    ev = RayEvaluator(sc, workers=2, address=cluster)
    try:
        ev.map(tasks[:2])  # both actors are up, their simulators made
        pids = ev.actor_pids()
        killed = []

        def kill_once(outcome):  # on the first result: actor 0 is flying a task, or is handed one next
            if not killed:
                killed.append(outcome.index)
                os.kill(pids[0], signal.SIGKILL)

        out = ev.map(tasks, on_done=kill_once)
        after = ev.actor_pids()
        again = ev.map(tasks[:2])
    finally:
        ev.close()
    assert ev.restarts == 1
    assert after[0] != pids[0] and after[1] == pids[1]
    assert [o.index for o in out] == list(range(8))
    assert all(o.error is None and o.episode is not None and o.episode.valid for o in out), [o.error for o in out]
    assert sorted(o.attempts for o in out) == [1] * 7 + [2]  # the rollout the actor died in, flown again
    reference = SerialEvaluator(sc).map(tasks)
    for a, b in zip(out, reference, strict=True):
        assert a.seed == b.seed
        assert np.array_equal(a.episode.data, b.episode.data)
    assert np.array_equal(again[1].episode.data, reference[1].episode.data)


def test_without_an_address_a_local_instance_is_started_on_loopback_and_shut_down(tmp_path):
    # In a fresh process that does not set the variable: the evaluator keeps its own instance on loopback.
    script = textwrap.dedent("""
        from ast_toolkit.evaluation.local import Task
        from ast_toolkit.evaluation.ray import RayEvaluator
        from ast_toolkit.policies.attacks import Noise
        from tests.test_campaign import _short

        ev = RayEvaluator(_short(), workers=1)  # imports Ray: nothing before it may
        import ray

        out = ev.map([Task(0, 7, Noise().spec())])
        print("workers", ev.workers, "valid", out[0].episode.valid)
        print("nodes", sorted(n["NodeManagerAddress"] for n in ray.nodes()))
        ev.close()
        print("initialized", ray.is_initialized())
    """)
    env = {k: v for k, v in os.environ.items() if k not in (LOCAL_ONLY_ENV, "RAY_ADDRESS")}
    done = subprocess.run([sys.executable, "-c", script], cwd=Path(__file__).resolve().parents[1], env=env,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert "workers 1 valid True" in lines
    assert "nodes ['127.0.0.1']" in lines
    assert "initialized False" in lines


def test_more_workers_than_the_cluster_has_cpus_is_one_message(tmp_path, cluster):
    scenario = tmp_path / "short.toml"
    scenario.write_text(_short(episodes=2).to_toml())
    out = tmp_path / "run"
    result = runner.invoke(app, ["run", str(scenario), "--backend", "ray", "--address", cluster,
                                 "--workers", str(HEAD_CPUS + 1), "--out", str(out)])
    assert result.exit_code == 2, result.output
    assert f"has {HEAD_CPUS} CPUs" in result.output and "Traceback" not in result.output
    assert not out.exists()  # refused before the run folder was written


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--backend", "ray", "--address", f"127.0.0.1:{_free_port()}"], "no Ray head answers"),
        (["--backend", "ray", "--address", "no port"], "campaign.address"),
        (["--address", "127.0.0.1:6379"], "--backend ray"),
    ],
)
def test_ray_user_errors_are_one_message_and_exit_code_2(args, needle, tmp_path):
    scenario = tmp_path / "short.toml"
    scenario.write_text(_short(episodes=2).to_toml())
    out = tmp_path / "run"
    result = runner.invoke(app, ["run", str(scenario), *args, "--out", str(out)])
    assert result.exit_code == 2, result.output
    assert needle in result.output and "Traceback" not in result.output
    assert not out.exists()


def test_bench_ray_prints_both_rates_and_their_ratio(tmp_path, cluster):
    scenario = tmp_path / "short.toml"
    scenario.write_text(_short().to_toml())
    result = runner.invoke(app, ["bench", "ray", str(scenario), "--episodes", "2", "--repeats", "1", "--workers", "1",
                                 "--address", cluster])
    assert result.exit_code == 0, result.output
    rates = {}
    for line in result.output.splitlines():
        for name in ("worker processes", "Ray actors"):
            if line.startswith(f"1 {name}:"):
                rates[name] = float(line.split(":")[1].split()[0])
        if line.startswith("Ray / processes"):
            ratio = float(line.split(":")[1].split()[0])
    assert set(rates) == {"worker processes", "Ray actors"} and all(r > 0 for r in rates.values())
    # One repeat: the ratio is that of the two printed rates (rounded to 0.01 episodes/s).
    assert ratio == pytest.approx(rates["Ray actors"] / rates["worker processes"], rel=0.05)
