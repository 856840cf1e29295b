"""The run folder's owner (ast_toolkit.runfolder): schemas with a version, readers, writers; and the
shared pieces written once (JSON codec, atomic write, retry policy, the evaluators' one-way imports)."""

import ast
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import ast_toolkit
from ast_toolkit import runfolder as rf
from ast_toolkit.analysis.report import ReportError, load_run
from ast_toolkit.campaign import Campaign, CampaignError
from ast_toolkit.cli import app
from ast_toolkit.evaluation.base import Outcome, Retries
from ast_toolkit.evaluation.local import SerialEvaluator
from ast_toolkit.fileio import atomic_file, atomic_write_text, json_default, to_json

from .test_campaign import _short

runner = CliRunner()
PACKAGE = Path(ast_toolkit.__file__).parent


def _fresh_modules(module: str) -> list[str]:
    code = (f"import sys, {module}; print(sorted(m for m in sys.modules if m.split('.')[0] == 'jsbsim' or "
            "m.startswith(('ast_toolkit.campaign', 'ast_toolkit.evaluation.local', 'ast_toolkit.agents', 'ast_toolkit.sim',"
            " 'ast_toolkit.traces', 'ast_toolkit.measures.behaviour'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.replace("'", '"'))


def test_the_run_folder_module_loads_neither_jsbsim_nor_the_simulator_nor_the_campaign():
    assert _fresh_modules("ast_toolkit.runfolder") == []


def _imports(path: Path) -> set[str]:
    """Every ast_toolkit module a file imports, at the top or inside a function."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("ast_toolkit"):
            found.add(node.module)
            found.update(f"{node.module}.{a.name}" for a in node.names)
        elif isinstance(node, ast.Import):
            found.update(a.name for a in node.names if a.name.startswith("ast_toolkit"))
    return found


def test_the_evaluators_import_one_way():
    # The Ray backend and the shared protocol never import the process backend (make_evaluator, in
    # ast_toolkit.evaluation.local, imports the Ray backend lazily): no local <-> ray cycle.
    assert "ast_toolkit.evaluation.local" not in _imports(PACKAGE / "evaluation" / "ray.py")
    assert not {"ast_toolkit.evaluation.local", "ast_toolkit.evaluation.ray"} & _imports(PACKAGE / "evaluation" / "base.py")


def test_no_module_reaches_into_the_campaign_for_the_run_folder():
    names = ["experiments/compare.py", "analysis/report.py", *(f"cli/{p.name}" for p in sorted((PACKAGE / "cli").glob("*.py")))]
    assert len(names) > 4
    for name in names:
        imported = _imports(PACKAGE / name)
        assert "ast_toolkit.campaign._read_csv" not in imported and "ast_toolkit.candidates" not in imported, name


def test_the_schema_names_the_oracles_and_descriptors_of_the_simulator():
    from ast_toolkit.contract import ORACLES
    from ast_toolkit.measures.behaviour import DESCRIPTORS

    assert rf.ORACLE_COLUMNS == tuple(f"{o}_s" for o in ORACLES)
    assert rf.DESCRIPTOR_COLUMNS == DESCRIPTORS


def test_tables_round_trip_with_their_columns(tmp_path):
    row = {k: "" for k in rf.EPISODE_COLUMNS} | {"episode": "0", "generation": "0", "seed": "7", "valid": "1",
                                                 "fitness": rf.fmt(0.1 + 0.2), "max_d_deg": "1.5", "duration_s": "3.0"}
    gen = {k: "" for k in rf.GENERATION_COLUMNS} | {"generation": "0", "episodes": "1", "best_fitness": "0.3"}
    rf.write_tables(tmp_path, [row], [gen])
    rows, names = rf.read_episodes(tmp_path)
    assert names == list(rf.EPISODE_COLUMNS) and rows == [row]
    assert float(rows[0]["fitness"]) == 0.1 + 0.2  # floats by repr, losslessly
    assert rf.read_generations(tmp_path) == [gen]
    (tmp_path / rf.GENERATIONS_FILE).write_text("generation\n0\n")
    with pytest.raises(rf.RunFolderError, match="columns missing: episodes, best_fitness"):
        rf.read_generations(tmp_path)
    assert (rf.fmt(None), rf.fmt(True), rf.fmt(False), rf.fmt(3)) == ("", "1", "0", "3")


def test_run_json_keys_are_the_schema(tmp_path):
    with pytest.raises(ValueError, match="not in RUN_JSON_KEYS: surprise"):
        rf.write_run_json(tmp_path, {"status": "running", "surprise": 1})


@pytest.fixture
def started(tmp_path):
    """A run folder as `ast-toolkit run` starts it (nothing flown)."""
    sc = _short(agent="random", episodes=4, params={"population": 2})
    run = tmp_path / "run"
    Campaign.start(sc, run, SerialEvaluator(sc))
    return run


def _set_version(run: Path, version) -> None:
    info = json.loads((run / rf.RUN_FILE).read_text())
    if version is None:
        del info["schema_version"]
    else:
        info["schema_version"] = version
    atomic_write_text(run / rf.RUN_FILE, json.dumps(info, indent=2) + "\n")


def test_run_json_records_the_schema_version_and_a_newer_folder_is_refused(started):
    info = json.loads((started / rf.RUN_FILE).read_text())
    assert list(info)[0] == "schema_version" and info["schema_version"] == rf.SCHEMA_VERSION
    assert set(info) <= set(rf.RUN_JSON_KEYS)
    for bad in (rf.SCHEMA_VERSION + 1, "1", True, 0):
        _set_version(started, bad)
        with pytest.raises(CampaignError, match="newer or unknown version of ast_toolkit"):
            Campaign.resume(started)
        with pytest.raises(rf.RunFolderError, match="schema version"):
            rf.read_run_json(started)
        result = runner.invoke(app, ["run", "--resume", str(started)])
        assert result.exit_code == 2, result.output
        assert "newer or unknown version" in result.output and "Traceback" not in result.output


def test_a_folder_written_before_the_version_is_version_1_and_resumes(started):
    _set_version(started, None)  # run.json as this toolkit wrote it before the schema version
    rf.read_run_json(started)
    camp = Campaign.resume(started)
    assert camp.agent.generation == 0
    assert json.loads((started / rf.RUN_FILE).read_text())["schema_version"] == rf.SCHEMA_VERSION


def test_the_report_refuses_a_newer_folder_in_one_line(started):
    rf.write_tables(started, [], [])
    load_run(started)
    _set_version(started, rf.SCHEMA_VERSION + 1)
    with pytest.raises(ReportError, match=r"run.json: run folder schema version 2, this ast_toolkit reads version 1"):
        load_run(started)


def test_one_json_codec():
    value = {"a": np.arange(3), "b": (np.float32(0.5), [np.int64(2)]), "c": {"d": np.bool_(True)}, "e": "x"}
    assert to_json(value) == {"a": [0, 1, 2], "b": [0.5, [2]], "c": {"d": True}, "e": "x"}
    assert json.dumps(value, default=json_default) == json.dumps(to_json(value))
    with pytest.raises(TypeError, match="not JSON data"):
        json.dumps({"x": object()}, default=json_default)


def test_one_atomic_write_leaves_nothing_behind_on_error(tmp_path):
    target = tmp_path / "sub" / "f.bin"
    with atomic_file(target, sync_dir=True) as f:
        f.write(b"one")
    with pytest.raises(RuntimeError), atomic_file(target) as f:
        f.write(b"two")
        raise RuntimeError("cut short")
    assert target.read_bytes() == b"one" and [p.name for p in target.parent.iterdir()] == ["f.bin"]


def test_the_retry_policy_counts_attempts_and_decides():
    retries = Retries(2, max_attempts=2)
    retries.start(0)
    bad = Outcome(0, 1, None, error="boom")
    assert not retries.final(0, bad) and bad.attempts == 1  # flown again
    retries.start(0)
    again = Outcome(0, 1, None, error="boom")
    assert retries.final(0, again) and again.attempts == 2  # recorded invalid
    retries.start(1)
    assert retries.final(1, Outcome(1, 2, None)) and retries.attempts == [2, 1]


def test_the_retry_policy_queues_a_failed_task_again_and_keeps_the_final_outcomes_in_order():
    done = []
    retries = Retries(2, max_attempts=2, on_done=done.append)
    assert list(retries.queue) == [0, 1]
    for i in (retries.queue.popleft(), retries.queue.popleft()):
        retries.start(i)
    ok = Outcome(11, 2, None)
    retries.settle(1, ok)
    retries.settle(0, Outcome(10, 1, None, error="the worker process died"))
    assert list(retries.queue) == [0] and done == [ok]  # task 0 goes round again
    retries.start(retries.queue.popleft())
    again = Outcome(10, 1, None, error="the worker process died")
    retries.settle(0, again)
    assert not retries.queue and done == [ok, again] and again.attempts == 2
    assert retries.results() == [again, ok]
