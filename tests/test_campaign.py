"""Campaigns: run folders, determinism across workers, faults, interruption and resume."""

import csv
import json
import os
import re
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from ast_toolkit.campaign import Campaign, CampaignError, episode_seed
from ast_toolkit.cli import app
from ast_toolkit.contract import ORACLES
from ast_toolkit.evaluation.local import ProcessEvaluator, SerialEvaluator, Task
from ast_toolkit.measures.behaviour import DESCRIPTORS, coverage_cell
from ast_toolkit.measures.objectives import sustained_d
from ast_toolkit.policies.attacks import Noise
from ast_toolkit.runfolder import EpisodeRow
from ast_toolkit.scenario import scenario_from_dict

from .conftest import DEFAULT_SCENARIO, episode_rows

runner = CliRunner()

# A short approach (200 ft, about 15 s to touchdown) keeps campaign tests quick.
SHORT = {"name": "short", "aircraft": {"h_agl_ft": 200.0},
         "campaign": {"agent": "cmaes", "episodes": 18, "params": {"population": 6}}}


def _short(**campaign):
    data = json.loads(json.dumps(SHORT))
    data["campaign"].update(campaign)
    return scenario_from_dict(data)


_rows = episode_rows


def test_sustained_d_is_the_monitor_robustness():
    d = np.array([0.0, 5.0, 5.0, 4.5, 6.0, 4.2, 1.0])
    assert sustained_d(d, 3) == 4.5
    assert sustained_d(d, 1) == 6.0
    assert sustained_d(d[:2], 3) == 0.0


@pytest.mark.slow
def test_a_campaign_on_the_default_scenario_writes_its_run_folder(tmp_path):
    out = tmp_path / "run"
    result = runner.invoke(app, ["run", str(DEFAULT_SCENARIO), "--agent", "random", "--budget", "4",
                                 "--workers", "2", "--out", str(out), "--param", "population=4"])
    assert result.exit_code == 0, result.output
    for name in ("scenario.toml", "run.json", "episodes.csv", "generations.csv", "best.json", "checkpoint.json"):
        assert (out / name).is_file(), name
    info = json.loads((out / "run.json").read_text())
    assert info["status"] == "finished" and info["episodes"] == 4 and info["agent"] == "random"
    rows = _rows(out)
    assert [int(r["episode"]) for r in rows] == [0, 1, 2, 3]
    assert all(r["valid"] == "1" for r in rows)
    assert [int(r["seed"]) for r in rows] == [episode_seed(0, i) for i in range(4)]
    best = json.loads((out / "best.json").read_text())
    assert best[0]["fitness"] == max(float(r["fitness"]) for r in rows)
    assert "monitor trips" in result.output and "random on mlp (seed 0)" in result.output
    trips = Counter(r["mechanism"] for r in rows if r["monitor_trip_s"] and r["valid"] == "1")
    expected = ", ".join(f"{n} {m}" for m, n in sorted(trips.items(), key=lambda kv: (-kv[1], kv[0]))) or "none"
    assert re.search(r"trips by mechanism\s+│ " + re.escape(expected), result.output), result.output
    assert not list(out.glob(".*.tmp"))  # nothing half-written left behind


@pytest.mark.slow
def test_results_do_not_depend_on_the_worker_count(tmp_path):
    sc = _short(episodes=12)
    Campaign.start(sc, tmp_path / "serial", SerialEvaluator(sc)).run()
    ev = ProcessEvaluator(sc, workers=2)
    try:
        Campaign.start(sc, tmp_path / "two", ev).run()
    finally:
        ev.close()
    assert (tmp_path / "serial" / "episodes.csv").read_text() == (tmp_path / "two" / "episodes.csv").read_text()
    assert (tmp_path / "serial" / "best.json").read_text() == (tmp_path / "two" / "best.json").read_text()


def test_a_rollout_that_raises_is_recorded_invalid_and_the_rest_is_kept():
    sc = _short()
    ev = SerialEvaluator(sc)
    out = ev.map([Task(0, 1, Noise().spec()), Task(1, 2, {"kind": "no_such_policy", "params": {}}),
                  Task(2, 3, Noise().spec())])
    assert [o.index for o in out] == [0, 1, 2]
    assert out[0].episode is not None and out[2].episode is not None
    assert out[1].episode is None and "no_such_policy" in out[1].error and out[1].attempts == 2


class KillingEvaluator(ProcessEvaluator):
    """Worker processes whose worker is killed (SIGKILL) the moment it reports starting chosen tasks:
    ``once`` on their first attempt only, ``always`` on every attempt (event-driven, no timer)."""

    def __init__(self, scenario, workers=2, once=(), always=()):
        super().__init__(scenario, workers)
        self.once, self.always, self.kills = set(once), set(always), []

    def map(self, tasks, on_done=None, on_start=None):
        def start(task, pid):
            if task.index in self.once or task.index in self.always:
                self.once.discard(task.index)
                self.kills.append(task.index)
                os.kill(pid, signal.SIGKILL)

        return super().map(tasks, on_done, start)


@pytest.mark.slow
def test_a_worker_that_dies_is_replaced_and_only_its_task_is_flown_again():
    sc = _short()
    tasks = [Task(i, i, Noise().spec()) for i in range(8)]
    ev = KillingEvaluator(sc, workers=2, once={3, 5})
    done = []
    try:
        out = ev.map(tasks, on_done=done.append)
    finally:
        ev.close()
    assert ev.kills == [3, 5] and ev.restarts == 2
    assert [o.index for o in out] == list(range(8))
    assert all(o.episode is not None and o.error is None for o in out), [o.error for o in out]
    # Two deaths in one batch: an attempt charged to each dead worker's task, to no other.
    assert [o.attempts for o in out] == [1, 1, 1, 2, 1, 2, 1, 1]
    assert sorted(o.index for o in done) == list(range(8))  # one callback per task, final outcome
    reference = SerialEvaluator(sc).map(tasks)
    for a, b in zip(out, reference, strict=True):
        assert np.array_equal(a.episode.data, b.episode.data)


@pytest.mark.slow
def test_two_worker_deaths_in_one_generation_change_nothing_in_the_run_folder(tmp_path):
    sc = _short(episodes=12)
    Campaign.start(sc, tmp_path / "calm", SerialEvaluator(sc)).run()
    ev = KillingEvaluator(sc, workers=2, once={1, 4})  # both in generation 0 (population 6)
    try:
        info = Campaign.start(sc, tmp_path / "hit", ev).run()
    finally:
        ev.close()
    assert ev.kills == [1, 4] and info["status"] == "finished"
    for name in ("episodes.csv", "generations.csv", "best.json"):
        assert (tmp_path / "hit" / name).read_text() == (tmp_path / "calm" / name).read_text(), name


@pytest.mark.slow
def test_a_task_that_kills_its_worker_every_time_is_invalid_and_the_campaign_warns(tmp_path, monkeypatch):
    import ast_toolkit.evaluation.local as evaluate

    killers = []

    def make(scenario, workers=0, backend="process", address=None):
        killers.append(KillingEvaluator(scenario, workers=2, always={2}))
        return killers[-1]

    monkeypatch.setattr(evaluate, "make_evaluator", make)
    scenario = tmp_path / "short.toml"
    scenario.write_text(_short(episodes=6).to_toml())
    out = tmp_path / "run"
    result = runner.invoke(app, ["run", str(scenario), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert killers[0].kills == [2, 2]  # max_attempts = 2
    rows = _rows(out)
    assert [r["valid"] for r in rows] == ["1", "1", "0", "1", "1", "1"]
    assert rows[2]["error"] == "the worker process died (killed by signal 9)" and rows[2]["fitness"] == ""
    assert "warning: episode 2: the worker process died (killed by signal 9), 2 attempts; recorded invalid" \
        in result.output


def test_an_existing_run_is_not_overwritten(tmp_path):
    sc = _short(episodes=6)
    Campaign.start(sc, tmp_path / "r", SerialEvaluator(sc)).run()
    with pytest.raises(CampaignError, match="--resume"):
        Campaign.start(sc, tmp_path / "r")


def _cli(*args):
    env = dict(os.environ, PYTHONHASHSEED="0")
    return [sys.executable, "-m", "ast_toolkit.cli", *args], env


@pytest.fixture(scope="module")
def short30(tmp_path_factory):
    """The short scenario with 30 episodes (5 generations) as a file, and its uninterrupted run."""
    base = tmp_path_factory.mktemp("short30")
    scenario = base / "short.toml"
    scenario.write_text(_short(episodes=30).to_toml())
    full = base / "full"
    cmd, env = _cli("run", str(scenario), "--out", str(full), "--workers", "1")
    subprocess.run(cmd, env=env, check=True, capture_output=True)
    return scenario, full


def _start_cut(scenario, cut, log, workers="1"):
    cmd, env = _cli("run", str(scenario), "--out", str(cut), "--workers", workers)
    # Ctrl-C as a terminal delivers it, even when the suite itself runs in the background (a
    # background job of a non-interactive shell inherits SIGINT ignored, and so would the campaign).
    return subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=log.open("w"),
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def _wait_for_line(log, needle, proc, timeout_s=120):
    """Wait until the campaign's stderr (not a terminal: one line per generation) holds ``needle``."""
    deadline = time.monotonic() + timeout_s
    while needle not in log.read_text():
        assert proc.poll() is None and time.monotonic() < deadline, log.read_text()
        time.sleep(0.05)


def _resume_matches(cut, full):
    cmd, env = _cli("run", "--resume", str(cut))
    done = subprocess.run(cmd, env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    for name in ("episodes.csv", "generations.csv", "best.json", "checkpoint.json", "history.jsonl"):
        assert (cut / name).read_text() == (full / name).read_text(), name
    assert json.loads((cut / "run.json").read_text())["status"] == "finished"


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGKILL])
@pytest.mark.slow
def test_an_interrupted_campaign_resumes_to_the_uninterrupted_result(tmp_path, sig, short30):
    scenario, full = short30
    cut, log = tmp_path / "cut", tmp_path / "cut.log"
    proc = _start_cut(scenario, cut, log)
    _wait_for_line(log, "cmaes: 12/30 episodes", proc)  # the second generation is written
    t0 = time.monotonic()
    proc.send_signal(sig)
    proc.wait(timeout=60)
    stopped_s = time.monotonic() - t0
    err = log.read_text()
    info = json.loads((cut / "run.json").read_text())
    assert info["status"] == "running" and 0 < info["episodes"] < 30
    if sig != signal.SIGKILL:
        # Stops at once, the episodes in flight dropped (the bound is generous: a shared machine).
        assert stopped_s < 20, stopped_s
        assert "--resume" in err and "Traceback" not in err and "episodes in flight were dropped" in err
    if sig == signal.SIGINT:
        assert proc.returncode == 130 and "interrupted during generation" in err
    if sig == signal.SIGTERM:
        assert proc.returncode == 143 and "terminated (SIGTERM) during generation" in err
    _resume_matches(cut, full)


def _children(pid):
    path = Path(f"/proc/{pid}/task/{pid}/children")
    return [int(c) for c in path.read_text().split()] if path.exists() else []


def _gone(pid):
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0] in ("Z", "X")
    except (FileNotFoundError, ProcessLookupError):
        return True


@pytest.mark.slow
def test_a_second_ctrl_c_kills_the_workers_at_once_and_the_folder_resumes(tmp_path, short30):
    scenario, full = short30
    cut, log = tmp_path / "cut", tmp_path / "cut.log"
    proc = _start_cut(scenario, cut, log, workers="2")
    _wait_for_line(log, "cmaes: 6/30 episodes", proc)
    workers = _children(proc.pid)
    assert len(workers) >= 2, workers  # the two workers (and multiprocessing's resource tracker)
    proc.send_signal(signal.SIGINT)
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=30)
    assert proc.returncode == 130, log.read_text()
    deadline = time.monotonic() + 30
    while not all(_gone(w) for w in workers):  # the workers die with the campaign, not later
        assert time.monotonic() < deadline, [w for w in workers if not _gone(w)]
        time.sleep(0.05)
    _resume_matches(cut, full)


@pytest.mark.slow
def test_resume_drops_rows_written_after_the_last_checkpoint(tmp_path):
    sc = _short(episodes=12)
    Campaign.start(sc, tmp_path / "full", SerialEvaluator(sc)).run()
    part = tmp_path / "part"
    camp = Campaign.start(sc.with_updates({"campaign.episodes": 6}), part, SerialEvaluator(sc))
    camp.run()
    # An interruption between the episodes table and the checkpoint: a row the checkpoint never saw.
    with open(part / "episodes.csv", "a") as f:
        f.write("6,1,0,9.9,1,,,,,,,,,,,,,,,,,,,,\n")
    Campaign.resume(part, {"campaign.episodes": 12}, SerialEvaluator(sc)).run()
    assert (part / "episodes.csv").read_text() == (tmp_path / "full" / "episodes.csv").read_text()


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["run", str(DEFAULT_SCENARIO), "--agent", "nope"], "unknown attacker 'nope'"),
        (["run", str(DEFAULT_SCENARIO), "--param", "sigmaa=1"], "campaign.params.sigmaa"),
        (["run", str(DEFAULT_SCENARIO), "--agent", "grid", "--policy", "mlp"], "bounded"),
        (["run", "--resume", "no/such/run"], "not a run folder"),
        (["run", "missing.toml"], "scenario file not found"),
    ],
)
def test_campaign_user_errors_are_one_message_and_exit_code_2(args, needle, tmp_path):
    result = runner.invoke(app, [*args, "--out", str(tmp_path / "x")] if "--resume" not in args and len(args) > 1
                           else args)
    assert result.exit_code == 2, result.output
    assert needle in result.output
    assert "Traceback" not in result.output


@pytest.mark.slow
def test_compare_writes_the_table_from_the_run_folders(tmp_path):
    scenario = tmp_path / "short.toml"
    scenario.write_text(_short().to_toml())
    out = tmp_path / "cmp"
    args = ["compare", str(scenario), "--agents", "random,cmaes", "--seeds", "2", "--budget", "6",
            "--workers", "2", "--out", str(out)]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    with open(out / "compare.csv", newline="") as f:
        table = list(csv.DictReader(f))
    assert [r["attacker"] for r in table] == ["random", "cmaes"]
    for r in table:
        infos = [json.loads((out / r["attacker"] / f"seed-{s}" / "run.json").read_text()) for s in range(2)]
        assert all(i["episodes"] == 6 and i["status"] == "finished" for i in infos)
        tripped = [i for i in infos if i["first_trip"]]
        assert float(r["tripped"]) == len(tripped) / 2
        assert float(r["best_d_median_deg"]) == pytest.approx(np.median([i["best_max_d_deg"] for i in infos]))
        assert 1 <= float(r["coverage_mean"]) <= int(r["coverage_union"]) <= 12
        rows = [list(csv.DictReader(open(out / r["attacker"] / f"seed-{s}" / "episodes.csv", newline="")))
                for s in range(2)]
        failing = [{coverage_cell(np.array([float(e[k]) for k in DESCRIPTORS])) for e in seed_rows
                    if any(e[f"{o}_s"] for o in ORACLES)} for seed_rows in rows]
        assert float(r["failing_cells_mean"]) == np.mean([len(f) for f in failing])
        assert int(r["failing_cells_union"]) == len(failing[0] | failing[1]) <= int(r["coverage_union"])
    md = (out / "compare.md").read_text()
    assert "| random | mlp |" in md and "| cmaes | fourier |" in md
    # Finished runs are kept: a second call flies nothing and writes the same table.
    before = (out / "compare.csv").read_text()
    stamps = sorted(p.stat().st_mtime_ns for p in out.glob("*/seed-*/episodes.csv"))
    again = runner.invoke(app, args)
    assert again.exit_code == 0
    assert sorted(p.stat().st_mtime_ns for p in out.glob("*/seed-*/episodes.csv")) == stamps
    assert (out / "compare.csv").read_text() == before


@pytest.mark.slow
def test_compare_with_a_budget_in_environment_steps(tmp_path):
    scenario = tmp_path / "short.toml"
    sc = _short()
    scenario.write_text(sc.to_toml())
    out = tmp_path / "cmp"
    steps = 2500
    args = ["compare", str(scenario), "--agents", "random", "--seeds", "1", "--steps", str(steps),
            "--workers", "1", "--out", str(out)]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    info = json.loads((out / "random" / "seed-0" / "run.json").read_text())
    assert info["budget"] == {"episodes": 0, "sim_seconds": steps * sc.fcc.frame_s}
    # The campaign stops at the first generation that reaches the budget: it used at least the
    # steps asked for, and one generation fewer would not have.
    gens = list(csv.DictReader(open(out / "random" / "seed-0" / "generations.csv", newline="")))
    assert float(gens[-1]["sim_seconds"]) >= steps * sc.fcc.frame_s
    assert len(gens) == 1 or float(gens[-2]["sim_seconds"]) < steps * sc.fcc.frame_s
    assert f"{steps:,} environment steps" in (out / "compare.md").read_text()


SMALL = {"random": {"population": 2}, "grid": {"population": 2, "points": 2}, "cem": {"population": 2},
         "cmaes": {"population": 2}, "fd": {}, "ars": {"directions": 1}, "es": {"population": 2},
         "curiosity_es": {"population": 2}, "ns_es": {"population": 2}, "map_elites": {"population": 2},
         "cma_me": {"emitters": 1, "batch": 2}, "go_explore": {"population": 2},
         "portfolio": {"arms": [{"agent": "random", "params": {"population": 2}}, {"agent": "cmaes"}]},
         "sac": {"episodes_per_generation": 2, "learning_starts": 0, "max_updates_per_generation": 5,
                 "critic_hidden": 32},
         "ramp_kl": {"episodes_per_generation": 1, "learning_starts": 0, "max_updates_per_generation": 5,
                     "critic_hidden": 32, "classifier_hidden": 32, "classifier_updates": 3, "lambda_imit": 0.5,
                     "nominal_episodes": 1},
         "ramp_w": {"episodes_per_generation": 2, "learning_starts": 0, "max_updates_per_generation": 5,
                    "critic_hidden": 32, "classifier_hidden": 32, "classifier_updates": 3},
         "leads": {"skills": 2, "learning_starts": 0, "max_updates_per_generation": 5, "critic_hidden": 32,
                   "sr_hidden": 16, "sr_features": 4, "sr_updates": 3, "sr_batch": 32}}


@pytest.mark.parametrize("name", sorted(SMALL))
def test_every_attacker_runs_a_real_campaign(name, tmp_path):
    from ast_toolkit.agents import AGENTS

    assert set(SMALL) == set(AGENTS), "a new attacker: give it a small setting here"
    policy = "tone" if name in ("grid", "fd") else None
    sc = _short(agent=name, episodes=2, params=SMALL[name], policy=policy)
    info = Campaign.start(sc, tmp_path / name, SerialEvaluator(sc)).run()
    assert info["status"] == "finished" and info["generations"] == 1 and info["episodes"] >= 2
    rows = _rows(tmp_path / name)
    assert len(rows) == info["episodes"] and all(r["valid"] == "1" for r in rows)
    assert float(rows[0]["fitness"]) == pytest.approx(float(rows[0]["sustained_d_deg"]))


def test_the_ray_backend_without_ray_installed_is_one_message(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # as if the ray extra were not installed
    scenario = tmp_path / "short.toml"
    scenario.write_text(_short(episodes=2).to_toml())
    out = tmp_path / "run"
    result = runner.invoke(app, ["run", str(scenario), "--backend", "ray", "--out", str(out)])
    assert result.exit_code == 2, result.output
    assert "pip install 'ast_toolkit[ray]'" in result.output and "Traceback" not in result.output
    assert not out.exists()


@pytest.mark.slow
def test_a_worker_that_dies_while_idle_is_replaced_without_charging_a_task():
    sc = _short()
    tasks = [Task(i, i, Noise().spec()) for i in range(4)]
    ev = ProcessEvaluator(sc, workers=2)
    try:
        ev.map(tasks[:2])
        victim = ev.worker_pids()[0]
        os.kill(victim, signal.SIGKILL)
        while ev._pool[0].process.is_alive():  # noqa: SLF001  (wait for the death to be seen)
            time.sleep(0.01)
        out = ev.map(tasks)
        after = ev.worker_pids()
    finally:
        ev.close()
    assert ev.restarts == 1 and victim not in after and len(after) == 2
    assert [o.attempts for o in out] == [1, 1, 1, 1] and all(o.error is None for o in out)


def test_the_run_summary_counts_the_trips_by_their_mechanism():
    from ast_toolkit.cli.campaigns import _trips_by_mechanism

    rows = [{"monitor_trip_s": "1.02", "mechanism": "high-frequency input"},
            {"monitor_trip_s": "", "mechanism": ""},
            {"monitor_trip_s": "73.7", "mechanism": "landing bounce / mode mismatch"},
            {"monitor_trip_s": "0.5", "mechanism": "high-frequency input"},
            {"monitor_trip_s": "2.0"},  # a run folder written before the cause columns
            {"monitor_trip_s": "0.3", "mechanism": "", "valid": "0"}]  # invalid: never a failure
    for row in rows[:5]:
        row.setdefault("valid", "1")
    rows = [EpisodeRow(r) for r in rows]
    assert _trips_by_mechanism(rows) == "2 high-frequency input, 1 landing bounce / mode mismatch, 1 not named"
    assert _trips_by_mechanism(rows[1:2]) == "none"
