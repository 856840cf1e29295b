"""Campaign faults: resume that refuses what it cannot trust, invalid episodes that are never
findings, a bounded checkpoint, capped record traces, file modes, per-episode progress."""

import dataclasses
import json
import os
import shutil
import tomllib

import pytest
import tomli_w
from typer.testing import CliRunner

from ast_toolkit.campaign import Campaign, CampaignError, CampaignStopped
from ast_toolkit.campaign.resume import campaign_settings
from ast_toolkit.cli import app
from ast_toolkit.contract import ORACLES, Event
from ast_toolkit.evaluation.local import ProcessEvaluator, SerialEvaluator
from ast_toolkit.fileio import atomic_write_text
from ast_toolkit.measures.behaviour import DESCRIPTORS
from ast_toolkit.runfolder import HISTORY_FILE, read_episodes

from .test_campaign import _rows, _short

runner = CliRunner()
TABLES = ("episodes.csv", "generations.csv", "best.json", "checkpoint.json")


@pytest.fixture(scope="module")
def one_generation(tmp_path_factory):
    """A finished run of one generation (6 episodes, CMA-ES) on the short scenario."""
    out = tmp_path_factory.mktemp("one") / "run"
    sc = _short(episodes=6)
    Campaign.start(sc, out, SerialEvaluator(sc)).run()
    return out


@pytest.fixture
def run_copy(one_generation, tmp_path):
    dst = tmp_path / "run"
    shutil.copytree(one_generation, dst)
    return dst


def _resume(run_dir, *args):
    return runner.invoke(app, ["run", "--resume", str(run_dir), "--budget", "12", *args])


def _one_line_error(result, needle):
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    first = result.output.strip().splitlines()
    assert len(first) == 1 and first[0].startswith("error: ") and needle in first[0], result.output


# -- resume trusts nothing it cannot check -----------------------------


@pytest.mark.parametrize(("section", "key", "value", "needle"), [
    ("adversary", "u_max_dps", 20.0, "adversary.u_max_dps (3.0 -> 20.0)"),
    ("campaign", "seed", 7, "campaign.seed (0 -> 7)"),
])
def test_resume_refuses_an_edited_scenario_and_names_what_differs(run_copy, section, key, value, needle):
    path = run_copy / "scenario.toml"
    data = tomllib.loads(path.read_text())
    data[section][key] = value
    path.write_text(tomli_w.dumps(data))
    before = (run_copy / "episodes.csv").read_text()
    result = _resume(run_copy)
    _one_line_error(result, needle)
    assert (run_copy / "episodes.csv").read_text() == before  # nothing flown, nothing mixed


def _settings_without(run_dir, key):
    """The run folder as a version without ``key`` wrote it: its settings do not hold the key."""
    from ast_toolkit.runfolder.files import write_settings

    data = json.loads((run_dir / "settings.json").read_text())["settings"]
    del data[key]
    write_settings(run_dir, data)


def test_a_run_from_a_version_without_a_key_resumes_while_the_key_holds_its_default(run_copy):
    _settings_without(run_copy, "campaign.parity_input")
    result = _resume(run_copy)
    assert result.exit_code == 0, result.output
    assert len(read_episodes(run_copy)[0]) == 12


def test_a_run_from_a_version_without_a_key_is_refused_when_the_key_is_set(run_copy):
    _settings_without(run_copy, "campaign.parity_input")
    path = run_copy / "scenario.toml"
    data = tomllib.loads(path.read_text())
    data["campaign"]["parity_input"] = True
    path.write_text(tomli_w.dumps(data))
    _one_line_error(_resume(run_copy), "campaign.parity_input ('unset' -> True)")


def test_the_settings_hash_leaves_out_the_keys_resume_may_change():
    sc = _short(episodes=6)
    moved = sc.with_updates({"campaign.episodes": 800, "campaign.workers": 3, "campaign.backend": "serial",
                             "campaign.sim_seconds": 5.0})
    assert campaign_settings(moved) == campaign_settings(sc)
    assert campaign_settings(sc.with_updates({"campaign.seed": 1})) != campaign_settings(sc)


@pytest.mark.parametrize(("damage", "needle"), [
    ("checkpoint", "checkpoint.json: missing, but generations.csv holds 1 completed generations"),
    ("episodes", "episodes.csv: missing, but the checkpoint covers 1 generations"),
    ("generations", "generations.csv: missing, but the checkpoint covers 1 generations"),
    ("agent", "the checkpoint is of attacker 'nope'"),
    ("settings", "settings.json: missing"),
    ("no_candidates", "candidates.jsonl: missing, but the checkpoint covers 6 episodes"),
    ("garbled_candidates", "candidates.jsonl: holds the policies of 5 of the 6 episodes the checkpoint covers "
                           "(first missing: episode 2)"),
    ("no_traces", "traces/episode-"),
    ("linked_traces", "traces: a symbolic link"),
    ("linked_table", "episodes.csv: a symbolic link (to /etc/passwd)"),
    ("letter_in_a_number", "episodes.csv: line 3: generation is 'x', expected an integer"),
    ("rows_missing", "episodes.csv: 4 rows before generation 1, the checkpoint covers 6 episodes"),
])
def test_resume_of_a_damaged_folder_is_one_line_and_exit_2(run_copy, damage, needle, tmp_path):
    episodes = run_copy / "episodes.csv"
    if damage == "agent":
        ckpt = json.loads((run_copy / "checkpoint.json").read_text())
        ckpt["agent"]["name"] = "nope"
        (run_copy / "checkpoint.json").write_text(json.dumps(ckpt))
    elif damage == "no_candidates":
        (run_copy / "candidates.jsonl").unlink()
    elif damage == "garbled_candidates":
        lines = (run_copy / "candidates.jsonl").read_text().splitlines(keepends=True)
        lines[2] = lines[2][:40] + "\n"
        (run_copy / "candidates.jsonl").write_text("".join(lines))
    elif damage == "no_traces":
        shutil.rmtree(run_copy / "traces")
    elif damage == "linked_traces":
        (tmp_path / "elsewhere").mkdir()
        shutil.move(run_copy / "traces", tmp_path / "elsewhere" / "traces")
        (run_copy / "traces").symlink_to(tmp_path / "elsewhere" / "traces")
    elif damage == "linked_table":
        episodes.unlink()
        episodes.symlink_to("/etc/passwd")
    elif damage == "letter_in_a_number":
        lines = episodes.read_text().splitlines(keepends=True)
        lines[2] = lines[2].replace(",0,", ",x,", 1)  # the generation column of the second episode
        episodes.write_text("".join(lines))
    elif damage == "rows_missing":
        episodes.write_text("".join(episodes.read_text().splitlines(keepends=True)[:5]))
    else:
        name = {"checkpoint": "checkpoint.json", "episodes": "episodes.csv", "generations": "generations.csv",
                "settings": "settings.json"}[damage]
        (run_copy / name).unlink()
    before = {p.name: p.read_bytes() for p in run_copy.iterdir() if p.is_file() and not p.is_symlink()}
    _one_line_error(_resume(run_copy), needle)
    assert "corrupt checkpoint" not in needle
    after = {p.name: p.read_bytes() for p in run_copy.iterdir() if p.is_file() and not p.is_symlink()}
    assert after == before  # refused before anything was written
    if damage == "linked_traces":
        assert len(list((tmp_path / "elsewhere" / "traces").iterdir())) == len(list((run_copy / "traces").iterdir()))


def test_a_garbled_timing_file_does_not_stop_a_resume(run_copy):
    (run_copy / "timing.json").write_text("{ garbled")
    result = _resume(run_copy)
    assert result.exit_code == 0, result.output
    assert json.loads((run_copy / "run.json").read_text())["episodes"] == 12
    assert json.loads((run_copy / "timing.json").read_text())["wall_s"] > 0.0


@pytest.mark.slow
def test_a_run_stopped_in_its_first_generation_restarts_cleanly(tmp_path, one_generation):
    sc = _short(episodes=6)
    for case in ("checkpoint at the start", "no checkpoint at all"):
        cut = tmp_path / case.replace(" ", "-")
        Campaign.start(sc, cut, SerialEvaluator(sc))  # stopped before its first generation ended
        if case == "no checkpoint at all":
            (cut / "checkpoint.json").unlink()
        # Leftovers of the interruption: a temporary file of an atomic write, a stray table row.
        (cut / ".episodes.csv.1a2b3c4d.tmp").write_text("half")
        (cut / "traces").mkdir(exist_ok=True)
        (cut / "traces" / ".episode-0000001.mcap.deadbeef.tmp").write_bytes(b"half")
        Campaign.resume(cut, evaluator=SerialEvaluator(sc)).run()
        for name in TABLES:
            assert (cut / name).read_text() == (one_generation / name).read_text(), (case, name)
        assert not list(cut.glob(".*.tmp")) and not list((cut / "traces").glob(".*.tmp"))


# -- invalid is never a finding -------------------------------------------------


class FaultingEvaluator(SerialEvaluator):
    """Flies every task for real, then marks the episodes of ``faulty`` (task indices) invalid with a
    sim_fault event of ``reason`` at ``frame``, keeping everything else they did (trips included)."""

    def __init__(self, scenario, faulty, reason="nonfinite_action", frame=5):
        super().__init__(scenario)
        self.faulty, self.reason, self.frame = set(faulty), reason, frame

    def map(self, tasks, on_done=None):
        out = super().map(tasks)
        for o in out:
            if o.index in self.faulty:
                ep = o.episode
                fault = Event(ep.duration_s, "sim_fault", {"reason": self.reason, "frame": self.frame})
                o.episode = dataclasses.replace(ep, oracles={**ep.oracles, "sim_fault": fault},
                                                events=[*ep.events, fault], end_reason="sim_fault")
            if on_done is not None:
                on_done(o)
        return out


@pytest.mark.slow
def test_an_invalid_episode_is_never_a_finding(tmp_path):
    # Random search on a short approach with a strong adversary (20 deg/s): every episode fails.
    sc = _short(agent="random", episodes=12, params={"population": 6}, policy="mlp", trace_records_only=False,
                traces_per_generation=6, failure_traces="all").with_updates({"adversary.u_max_dps": 20.0})
    Campaign.start(sc, tmp_path / "calm", SerialEvaluator(sc)).run()
    calm = _rows(tmp_path / "calm")
    failing = {int(r["episode"]) for r in calm if any(r[f"{o}_s"] for o in ORACLES if o != "sim_fault")}
    tripped = {int(r["episode"]) for r in calm if r["monitor_trip_s"]}
    faulty = set(range(0, 12, 2))  # marked invalid, whatever they did
    assert failing & faulty and failing - faulty, "the test needs failing episodes on both sides"
    info = Campaign.start(sc, tmp_path / "hit", FaultingEvaluator(sc, faulty)).run()
    assert info["failures"] == len(failing - faulty) and info["trips"] == len(tripped - faulty)
    assert info["first_trip"] is None or info["first_trip"]["episode"] not in faulty
    rows = _rows(tmp_path / "hit")
    for r, c in zip(rows, calm, strict=True):
        bad = int(r["episode"]) in faulty
        assert r["valid"] == ("0" if bad else "1")
        assert (r["invalid_reason"], r["invalid_frame"]) == (("nonfinite_action", "5") if bad else ("", ""))
        assert r["fitness"] == ("" if bad else c["fitness"])
        if bad:
            assert r["trace"] == ""  # no trace of an invalid episode
        assert r["max_d_deg"] == c["max_d_deg"]  # what it did is still in the table
        assert all((r[k] == "") == bad for k in DESCRIPTORS)  # but it has no behaviour descriptors
    best = json.loads((tmp_path / "hit" / "best.json").read_text())
    assert best and not {b["episode"] for b in best} & faulty
    traced = {int(p.stem.split("-")[1]) for p in (tmp_path / "hit" / "traces").glob("episode-*.mcap")}
    assert traced and not traced & faulty
    valid_d = [float(r["max_d_deg"]) for r in rows if r["valid"] == "1"]
    assert info["best_max_d_deg"] == max(valid_d)


@pytest.mark.slow
def test_a_campaign_of_mostly_invalid_episodes_stops_with_exit_3(tmp_path, monkeypatch):
    import ast_toolkit.evaluation.local as evaluate

    monkeypatch.setattr(evaluate, "make_evaluator",
                        lambda sc, *a, **k: FaultingEvaluator(sc, {i for i in range(60) if i % 6 < 4}, "divergence"))
    scenario = tmp_path / "short.toml"
    scenario.write_text(_short(episodes=60).to_toml())
    out = tmp_path / "run"
    result = runner.invoke(app, ["run", str(scenario), "--out", str(out)])
    assert result.exit_code == 3, result.output
    assert "campaign stopped: more than half of the episodes were invalid in 3 generations in a row " \
           "(generations 0 to 2); commonest reason: divergence (12 of 12 invalid episodes)" in result.output
    info = json.loads((out / "run.json").read_text())
    assert info["status"] == "stopped" and "divergence" in info["stop_reason"] and info["episodes"] == 18
    with pytest.raises(CampaignStopped):  # resuming does not fly on: the same stop, at once
        Campaign.resume(out, evaluator=FaultingEvaluator(_short(), set())).run()
    assert len(_rows(out)) == 18


@pytest.mark.slow
def test_compare_stops_with_exit_3_when_a_campaign_is_mostly_invalid(tmp_path, monkeypatch):
    import ast_toolkit.experiments.compare as compare

    monkeypatch.setattr(compare, "make_evaluator",
                        lambda sc, *a, **k: FaultingEvaluator(sc, set(range(60)), "divergence"))
    scenario = tmp_path / "short.toml"
    scenario.write_text(_short(episodes=60).to_toml())
    result = runner.invoke(app, ["compare", str(scenario), "--agents", "cmaes", "--seeds", "1", "--budget", "60",
                                 "--out", str(tmp_path / "cmp")])
    assert result.exit_code == 3, result.output
    assert "commonest reason: divergence" in result.output and "Traceback" not in result.output


# -- the disk -------------------------------------------------------------------


@pytest.mark.slow
def test_the_checkpoint_stays_small_and_resume_cuts_the_history_back(tmp_path):
    sc = _short(episodes=24)
    full = tmp_path / "full"
    sizes = []
    camp = Campaign.start(sc, full, SerialEvaluator(sc))
    camp.run(lambda p: sizes.append((full / "checkpoint.json").stat().st_size))
    assert len(sizes) == 4
    # CMA-ES's history (6 solutions and their fitness a generation) goes to history.jsonl, one line a
    # generation; the checkpoint holds the small state only (today it grew by ~2 KB a generation;
    # best.json's ten entries, inside it, are full from the second generation on).
    assert "history" not in json.loads((full / "checkpoint.json").read_text())["agent"]["agent"]
    assert sizes[3] - sizes[2] < 500, sizes
    lines = (full / HISTORY_FILE).read_text().splitlines()
    assert len(lines) == 4 and all(len(json.loads(line)["history"]) == 1 for line in lines)
    assert json.loads((full / "checkpoint.json").read_text())["history_lines"] == 4

    part = tmp_path / "part"
    Campaign.start(sc.with_updates({"campaign.episodes": 12}), part, SerialEvaluator(sc)).run()
    # Cut short between appending its history line and writing its checkpoint, mid-line too.
    with open(part / HISTORY_FILE, "a") as f:
        f.write(lines[2] + "\n" + lines[3][:17])
    Campaign.resume(part, {"campaign.episodes": 24}, SerialEvaluator(sc)).run()
    for name in (*TABLES, HISTORY_FILE):
        assert (part / name).read_text() == (full / name).read_text(), name


@pytest.mark.slow
def test_record_traces_are_capped_by_campaign_max_record_traces(tmp_path):
    sc = _short(episodes=12, trace_records_only=False, traces_per_generation=3, max_failure_traces=0,
                max_record_traces=4)
    Campaign.start(sc, tmp_path / "r", SerialEvaluator(sc)).run()
    traced = [r["episode"] for r in _rows(tmp_path / "r") if r["trace"]]
    assert len(traced) == 4 == len(list((tmp_path / "r" / "traces").glob("*.mcap")))  # 6 without the cap
    assert json.loads((tmp_path / "r" / "checkpoint.json").read_text())["record_traces"] == 4


@pytest.mark.parametrize(("umask", "mode"), [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_files_are_written_with_the_umask(tmp_path, umask, mode):
    old = os.umask(umask)
    try:
        path = atomic_write_text(tmp_path / "x.json", "{}\n")
    finally:
        os.umask(old)
    assert path.stat().st_mode & 0o777 == mode


def test_run_files_and_traces_have_the_same_mode(one_generation):
    modes = {p.name: p.stat().st_mode & 0o777 for p in [*one_generation.glob("*.*"), *one_generation.glob("traces/*")]}
    assert len(set(modes.values())) == 1, modes


# -- progress ---------------------------------------------------------------------


@pytest.mark.parametrize("backend", ["serial", "process"])
@pytest.mark.slow
def test_the_progress_callback_sees_every_episode(tmp_path, backend):
    sc = _short(episodes=12)
    ev = SerialEvaluator(sc) if backend == "serial" else ProcessEvaluator(sc, workers=2)
    seen, gens = [], []
    try:
        info = Campaign.start(sc, tmp_path / backend, ev).run(lambda p: gens.append(len(seen)), on_episode=seen.append)
    finally:
        ev.close()
    assert len(seen) == info["episodes"] == 12 and gens == [6, 12]
    assert sorted(o.index for o in seen) == list(range(12))


@pytest.mark.slow
def test_without_a_terminal_progress_is_one_plain_line_per_generation(tmp_path):
    scenario = tmp_path / "short.toml"
    scenario.write_text(_short(episodes=12).to_toml())
    result = runner.invoke(app, ["run", str(scenario), "--out", str(tmp_path / "run"), "--workers", "1"])
    assert result.exit_code == 0, result.output
    lines = [line for line in result.output.splitlines() if line.startswith("cmaes: ")]
    assert [line.split(",")[0] for line in lines] == ["cmaes: 6/12 episodes", "cmaes: 12/12 episodes"]
    assert "eta 0:" in lines[0] and "eta -" in lines[1]


@pytest.mark.slow
def test_the_progress_counts_simulated_seconds_against_a_simulated_time_budget(tmp_path):
    scenario = tmp_path / "short.toml"
    scenario.write_text(_short(episodes=0, sim_seconds=60.0).to_toml())
    result = runner.invoke(app, ["run", str(scenario), "--out", str(tmp_path / "run"), "--workers", "1"])
    assert result.exit_code == 0, result.output
    lines = [line for line in result.output.splitlines() if line.startswith("cmaes: ")]
    gens = json.loads((tmp_path / "run" / "run.json").read_text())
    assert len(lines) == gens["generations"] and lines[-1].split(",")[0] == f"cmaes: {gens['sim_seconds']:,.0f}/60 simulated s"


@pytest.mark.parametrize(("agent", "params"), [("map_elites", {"population": 3}), ("ns_es", {"population": 4})])
@pytest.mark.slow
def test_attackers_with_an_append_only_history_resume_exactly(tmp_path, agent, params):
    n = 2 * params["population"]
    sc = _short(agent=agent, episodes=n, params=params)
    Campaign.start(sc, tmp_path / "full", SerialEvaluator(sc)).run()
    part = tmp_path / "part"
    Campaign.start(sc.with_updates({"campaign.episodes": n // 2}), part, SerialEvaluator(sc)).run()
    Campaign.resume(part, {"campaign.episodes": n}, SerialEvaluator(sc)).run()
    for name in (*TABLES, HISTORY_FILE):
        assert (part / name).read_text() == (tmp_path / "full" / name).read_text(), name
    assert len((part / HISTORY_FILE).read_text().splitlines()) == 2


# -- a campaign that fails before its first generation ----------------------------------------------


@pytest.mark.slow
def test_a_campaign_that_fails_before_its_first_generation_leaves_a_folder_a_rerun_takes_over(tmp_path, monkeypatch):
    from ast_toolkit.agents.cmaes import CMAES

    short = tmp_path / "short.toml"
    short.write_text('name = "short"\n[aircraft]\nh_agl_ft = 200.0\n[campaign]\nagent = "cmaes"\nepisodes = 6\n'
                     'backend = "serial"\n[campaign.params]\npopulation = 6\n')
    out = tmp_path / "run"

    def refuses(self):
        raise AssertionError("the optimiser refused its settings")

    with monkeypatch.context() as m:
        m.setattr(CMAES, "_ask", refuses)
        failed = runner.invoke(app, ["run", str(short), "--out", str(out)])
    assert failed.exit_code == 1 and isinstance(failed.exception, AssertionError)  # our bug: loud
    info = json.loads((out / "run.json").read_text())
    assert (info["status"], info["episodes"]) == ("failed", 0)
    assert info["stop_reason"] == "AssertionError: the optimiser refused its settings"
    (out / "notes.txt").write_text("the user's own file stays")

    again = runner.invoke(app, ["run", str(short), "--out", str(out)])
    assert again.exit_code == 0, again.output
    fresh = tmp_path / "fresh"
    assert runner.invoke(app, ["run", str(short), "--out", str(fresh)]).exit_code == 0
    for name in (*TABLES, "candidates.jsonl"):
        assert (out / name).read_text() == (fresh / name).read_text(), name
    assert json.loads((out / "run.json").read_text())["status"] == "finished"
    assert (out / "notes.txt").read_text() == "the user's own file stays"

    # A run that failed after its first generation is not taken over: it resumes.
    with monkeypatch.context() as m:
        m.setattr(CMAES, "_ask", refuses)
        assert runner.invoke(app, ["run", "--resume", str(out), "--budget", "12"]).exit_code == 1
    assert json.loads((out / "run.json").read_text())["status"] == "failed"
    _one_line_error(runner.invoke(app, ["run", str(short), "--out", str(out)]), "holds a run already")
    assert runner.invoke(app, ["run", "--resume", str(out), "--budget", "12"]).exit_code == 0
    assert json.loads((out / "run.json").read_text())["episodes"] == 12


def test_one_campaign_writes_a_run_folder_at_a_time(tmp_path):
    """A second campaign on a folder being written (start or resume, this process or another) is
    refused with one line and writes nothing; the lock goes with the campaign's end or its process."""
    import subprocess
    import sys
    from pathlib import Path

    sc = _short(episodes=6)
    camp = Campaign.start(sc, tmp_path / "run", SerialEvaluator(sc))
    before = {p.name: p.read_bytes() for p in (tmp_path / "run").iterdir() if p.is_file()}
    with pytest.raises(CampaignError, match=r"another campaign is writing this run folder"):
        Campaign.resume(tmp_path / "run", {"campaign.episodes": 12})
    other = subprocess.run([str(Path(sys.executable).parent / "ast-toolkit"), "run", "--resume", str(tmp_path / "run")],
                           capture_output=True, text=True, timeout=120)
    assert other.returncode == 2 and "another campaign is writing this run folder" in other.stderr
    assert len(other.stderr.strip().splitlines()) == 1
    assert {p.name: p.read_bytes() for p in (tmp_path / "run").iterdir() if p.is_file()} == before
    camp.run()  # released at its end
    Campaign.resume(tmp_path / "run", {"campaign.episodes": 12}, SerialEvaluator(sc)).run()
    assert len((tmp_path / "run" / "candidates.jsonl").read_text().splitlines()) == 12
