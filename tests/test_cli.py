import os
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest
from typer.testing import CliRunner

from ast_toolkit import __version__
from ast_toolkit.cli import app
from ast_toolkit.scenario import DEFAULT_SCENARIO_PATH, default_scenario_toml, scenario_from_dict

from .conftest import DEFAULT_SCENARIO, ROOT

runner = CliRunner()


def test_help_on_every_command():
    for args in (["--help"], ["simulate", "--help"], ["bench", "--help"], ["bench", "sim", "--help"],
                 ["scenario", "--help"], ["scenario", "init", "--help"], ["scenario", "check", "--help"]):
        result = runner.invoke(app, args)
        assert result.exit_code == 0, args
        assert "Usage" in result.output


def test_version_is_the_package_version():
    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0
    version = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    assert result.stdout.strip() == f"ast-toolkit {version}" == f"ast-toolkit {__version__}"


def test_simulate_a_scripted_attack_prints_the_trip():
    result = runner.invoke(app, ["simulate", str(DEFAULT_SCENARIO), "--attack", "bangbang", "--param", "delay=1"])
    assert result.exit_code == 0, result.output
    assert "monitor_trip at" in result.output
    assert "integrator gap" in result.output


def test_unknown_attack_or_parameter_is_a_clear_error():
    result = runner.invoke(app, ["simulate", str(DEFAULT_SCENARIO), "--attack", "laser"])
    assert result.exit_code == 2
    assert "unknown attack" in result.output and "bangbang" in result.output
    result = runner.invoke(app, ["simulate", str(DEFAULT_SCENARIO), "--attack", "sine", "--param", "speed=3"])
    assert result.exit_code == 2
    assert "'speed'" in result.output and "freq_hz" in result.output


@pytest.mark.slow
def test_bench_sim_flies_the_packaged_scenario_from_any_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = runner.invoke(app, ["bench", "sim", "--episodes", "1", "--repeats", "1"])
    assert result.exit_code == 0, result.output
    assert "raw JSBSim" in result.output and "full environment" in result.output and "ratio" in result.output


def test_simulate_without_a_scenario_flies_the_packaged_default_from_any_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = runner.invoke(app, ["simulate"])
    assert result.exit_code == 0, result.output
    assert "a320_landing: nominal (seed 0)" in result.stdout
    assert "landed after" in result.stdout and "oracles fired │ none" in result.stdout
    assert list(tmp_path.iterdir()) == []


def test_run_without_a_scenario_takes_the_packaged_default_and_its_run_folder(tmp_path, monkeypatch):
    # A run folder that holds a run already: the command stops before flying, after it has loaded the
    # packaged scenario and derived the folder runs/<its name>-<agent>-seed<N> in the current folder.
    monkeypatch.chdir(tmp_path)
    held = tmp_path / "runs" / "a320_landing-random-seed0"
    held.mkdir(parents=True)
    (held / "run.json").write_text("{}")
    result = runner.invoke(app, ["run", "--agent", "random", "--budget", "1", "--backend", "serial"])
    assert result.exit_code == 2
    assert result.stderr.splitlines()[0] == (
        "error: runs/a320_landing-random-seed0: holds a run already; continue it with --resume "
        "runs/a320_landing-random-seed0, or choose another --out")


@pytest.mark.parametrize("name", ["../../escaped", "/tmp/ast-toolkit-escaped"])
def test_a_scenario_name_cannot_write_outside_runs(tmp_path, monkeypatch, name):
    work = tmp_path / "a" / "b"
    work.mkdir(parents=True)
    monkeypatch.chdir(work)
    evil = tmp_path / "evil.toml"
    evil.write_text(f'name = "{name}"\n')
    result = runner.invoke(app, ["run", str(evil), "--agent", "random", "--param", "population=1", "--budget", "1",
                                 "--backend", "serial"])
    assert result.exit_code == 2
    assert result.stderr.splitlines()[0].startswith(f"error: {evil}: key 'name': value '{name}': must be a name of")
    assert sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*")) == ["a", "a/b", "evil.toml"]
    assert not os.path.exists("/tmp/ast-toolkit-escaped-random-seed0")


def _bad_inputs(tmp_path):
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    inputs = tmp_path / "inputs"  # files the inputs below name; nothing else may appear
    inputs.mkdir()
    short = inputs / "short.toml"
    short.write_text('name = "short"\n[aircraft]\nh_agl_ft = 200.0\n[campaign]\nagent = "cmaes"\n'
                     'policy = "fourier"\nbackend = "serial"\n')
    no_budget = inputs / "no_budget.toml"
    no_budget.write_text('name = "short"\n[campaign]\nepisodes = 0\nsim_seconds = 0\n')
    trace = ROOT / "tests" / "data" / "trace_format2.mcap"
    taken = inputs / "taken"  # a folder with a file in it, no run
    taken.mkdir()
    (taken / "notes.txt").write_text("mine")
    control = []
    for ch in "\x00\x01\t\n\r\x1b\x7f":
        path = inputs / f"key-{ord(ch):02x}.toml"
        path.write_text(f'name = "short"\n[campaign.params]\n"a{ch.encode("unicode_escape").decode()}b" = 1\n'
                        .replace("\\x", "\\u00"))
        shown = repr(f"a{ch}b")[1:-1]
        control.append((["scenario", "check", str(path)],
                        f"error: {path}: key 'campaign.params.{shown}': a key must not hold control characters "
                        f"(found U+{ord(ch):04X})"))
        control.append((["run", str(short), "--param", f"a{ch}b=1"],
                        f"error: --param {shown}: a key must not hold control characters (found U+{ord(ch):04X})"))
    return [*control,
        (["run", str(short), "--budget", "8", "--param", "sigma=1e308"],
         f"error: {short} with --param: attacker 'cmaes': campaign.params.sigma: Input should be less than or "
         "equal to 10"),
        (["run", str(short), "--out", ""], "error: --out .: a folder that holds files but no run; a new run writes "
                                           "only into a new or empty folder"),
        (["run", str(short), "--out", str(taken)], f"error: --out {taken}: a folder that holds files but no run"),
        (["scenario", "check", str(no_budget)],
         f"error: {no_budget}: keys 'campaign.episodes' (0) and 'campaign.sim_seconds' (0.0): campaign.episodes "
         "and campaign.sim_seconds are both 0: give the campaign a budget"),
        (["run", str(no_budget)], f"error: {no_budget}: keys 'campaign.episodes' (0) and 'campaign.sim_seconds'"),
        (["view", str(trace), "--save", str(a_file / "x.rrd")],
         f"error: --save {a_file / 'x.rrd'}: cannot write the recording (File exists: {a_file})"),
        (["view", str(trace), "--save", "/proc/x.rrd"],
         "error: --save /proc/x.rrd: cannot write the recording (No such file or directory"),
        (["simulate", "--seed", "-1"], "error: Invalid value for '--seed': Input should be greater than or equal to 0"),
        (["simulate", "--seed", "x"], "error: Invalid value for '--seed'"),
        (["simulate", "--bogus"], "error: No such option: --bogus"),
        (["simulate", str(tmp_path / "missing.toml")], f"error: {tmp_path / 'missing.toml'}: scenario file not found"),
        (["simulate", "--param", "delay=1"], "error: --param needs --attack"),
        (["simulate", "--attack", "chirp", "--param", "duration_s=0"], "error: --attack chirp --param duration_s=0: must be > 0"),
        (["simulate", "--attack", "bangbang", "--param", "half_period_frames=0"],
         "error: --attack bangbang --param half_period_frames=0: must be an integer >= 1"),
        (["simulate", "--attack", "bangbang", "--param", "half_period_frames=1.5"],
         "error: --attack bangbang --param half_period_frames=1.5: must be an integer >= 1"),
        (["simulate", "--attack", "integrator", "--param", "rise_frames=0"],
         "error: --attack integrator --param rise_frames=0: must be an integer >= 1"),
        (["simulate", "--attack", "bounce", "--param", "u=nan"], "error: --param u=nan: must be a finite number"),
        (["simulate", "--attack", "constant", "--param", "u=2"],
         "error: --attack constant --param u=2: must be between -1.0 and 1.0"),
        (["simulate", "--attack", "sine", "--param", "freq_hz=fast"], "error: --param freq_hz=fast: expected a number"),
        (["simulate", "--attack", "sine", "--param", "freq_hz"], "error: --param 'freq_hz': expected KEY=VALUE"),
        (["run", "--param", "sigma=inf"], "error: --param sigma=inf: must be a finite number"),
        (["run", "--out", str(a_file)], f"error: --out {a_file}: exists and is not a folder"),
        (["run", "--out", str(a_file / "run")], f"error: --out {a_file / 'run'}: cannot be created ({a_file} is a file"),
        (["run", "--workers", "100000"],
         "error: --workers 100000: must be an integer between 0 and 512 (campaign.workers)"),
        (["run", "--workers", "-1"], "error: Invalid value for '--workers'"),
        (["run", "--policy", "nope"],
         "error: --policy 'nope': must be \"mlp\", \"linear\", \"fourier\", \"tone\", \"event\", \"square\", \"pulse\", \"m3211\", \"piecewise\" or \"battery\" (campaign.policy)"),
        (["run", "--backend", "nope"], "error: --backend 'nope': must be \"process\", \"serial\" or \"ray\" (campaign.backend)"),
        (["run", "--backend", "ray", "--address", "head:99999"],
         "error: --address 'head:99999': the port must be between 1 and 65535 (HOST:PORT or auto) (campaign.address)"),
        (["run", "--agent", "../x"], "error: --agent '../x': must be a name of letters"),
        (["compare", "--policy", "nope"], "error: --policy 'nope': must be \"mlp\""),
        (["compare", "--out", str(a_file)], f"error: --out {a_file}: exists and is not a folder"),
        (["scenario", "check"], "error: Missing argument 'file'"),
    ]


def test_bad_inputs_are_one_line_errors_with_exit_code_2(tmp_path, monkeypatch):
    cases = _bad_inputs(tmp_path)
    monkeypatch.chdir(tmp_path)
    for args, first_line in cases:
        result = runner.invoke(app, args)
        assert result.exit_code == 2, (args, result.output)
        lines = result.stderr.splitlines()
        assert lines and lines[0].startswith(first_line), (args, lines)
        assert "Traceback" not in result.output and "pydantic.dev" not in result.output, args
        assert result.stdout == "", args
    # Nothing flown, no run folder, nothing written among the inputs.
    assert sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*") if "key-" not in p.name) == [
        "a_file", "inputs", "inputs/no_budget.toml", "inputs/short.toml", "inputs/taken", "inputs/taken/notes.txt"]


def test_the_installed_command_prints_one_line_errors(tmp_path):
    cmd = [sys.executable, "-m", "ast_toolkit.cli"]
    out = subprocess.run([*cmd, "simulate", "--seed", "-1"], capture_output=True, text=True, cwd=tmp_path)
    assert out.returncode == 2
    assert out.stderr.splitlines() == ["error: Invalid value for '--seed': Input should be greater than or equal to 0 "
                                       "(see `python -m ast_toolkit.cli simulate --help`)"]
    out = subprocess.run([*cmd, "--version"], capture_output=True, text=True, cwd=tmp_path)
    assert (out.returncode, out.stdout) == (0, f"ast-toolkit {__version__}\n")


@pytest.mark.slow
def test_the_wheel_holds_the_default_scenario_and_flies_it_from_any_folder(tmp_path, wheel):
    with zipfile.ZipFile(wheel) as zf:
        assert zf.read("ast_toolkit/data/a320_landing.toml").decode() == default_scenario_toml()
        zf.extractall(tmp_path / "site")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {**os.environ, "PYTHONPATH": str(tmp_path / "site")}
    code = ("import sys, ast_toolkit.cli as cli; assert cli.__file__.startswith(sys.argv[1]), cli.__file__; "
            "sys.argv = ['ast-toolkit', 'simulate', '--attack', 'bangbang']; cli.main()")
    out = subprocess.run([sys.executable, "-c", code, str(tmp_path / "site")], capture_output=True, text=True,
                         cwd=elsewhere, env=env)
    assert out.returncode == 0, out.stderr
    assert "a320_landing: bangbang (seed 0)" in out.stdout and "monitor_trip at" in out.stdout
    assert DEFAULT_SCENARIO_PATH.read_text() == default_scenario_toml()


@pytest.mark.parametrize(
    ("kind", "params", "message"),
    [
        ("chirp", {"duration_s": 0.0}, "duration_s=0.0: must be > 0"),
        ("bangbang", {"half_period_frames": 0}, "half_period_frames=0: must be an integer >= 1"),
        ("bangbang", {"half_period_frames": 1.5}, "half_period_frames=1.5: must be an integer >= 1"),
        ("integrator", {"rise_frames": 0}, "rise_frames=0: must be an integer >= 1"),
        ("bounce", {"u": float("nan")}, "u=nan: must be a finite number"),
        ("noise", {"delay": float("inf")}, "delay=inf: must be a finite number"),
        ("sine", {"start_s": -1.0}, "start_s=-1.0: must be >= 0.0"),
    ],
)
def test_attack_parameters_are_checked_when_built_from_a_spec_too(kind, params, message):
    from ast_toolkit.policies import PolicySpecError, policy_from_spec

    with pytest.raises(PolicySpecError) as err:
        policy_from_spec({"kind": kind, "params": params})
    assert str(err.value).endswith(message)


def test_trace_of_an_episode_without_a_frame_is_one_line_and_writes_nothing(tmp_path):
    from ast_toolkit.policies import ConstantPolicy
    from ast_toolkit.runfolder import EPISODE_COLUMNS, append_candidates, csv_text, write_scenario

    # 134 kt +- 5 kt: seed 8 draws a start below the trim envelope (tests/test_aircraft.py).
    sc = scenario_from_dict({"name": "short", "aircraft": {"vc_kts": 134.0},
                             "dispersion": {"vc_sd_kts": 5.0}, "episode": {"max_time_s": 2.0}})
    run = tmp_path / "run"
    run.mkdir()
    write_scenario(run, sc.to_toml())
    row = dict.fromkeys(EPISODE_COLUMNS, "") | {"episode": "0", "generation": "0", "seed": "8", "valid": "0",
                                                "invalid_reason": "untrimmable", "invalid_frame": "0"}
    (run / "episodes.csv").write_text(csv_text(EPISODE_COLUMNS, [row]))
    append_candidates(run, 0, [(0, 8, ConstantPolicy(0.0, 0.0).spec())])
    result = runner.invoke(app, ["trace", str(run), "0"])
    assert result.exit_code == 2, result.output
    assert result.stderr.strip() == (f"error: {run}: episode 0 (seed 8) has no frame to trace: it is invalid "
                                     "from its start (untrimmable); nothing written")
    assert not (run / "traces").exists()


def test_an_unexpected_error_in_the_installed_command_is_one_traceback_of_it(tmp_path):
    # Our bug, not the user's: it stays loud (its traceback, exit 1), and the command's own error
    # handling must not crash on top of it with a second traceback.
    (tmp_path / "sitecustomize.py").write_text(
        "import ast_toolkit.scenario as s\n"
        "def load_scenario(*args, **kwargs):\n"
        "    raise RuntimeError('planted bug')\n"
        "s.load_scenario = load_scenario\n")
    command = Path(sys.executable).with_name("ast-toolkit")
    assert command.is_file(), "the set-up installs the ast-toolkit command beside the interpreter"
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    out = subprocess.run([str(command), "scenario", "check", str(DEFAULT_SCENARIO)], capture_output=True, text=True,
                         cwd=tmp_path, env=env)
    assert out.returncode == 1, out.stderr
    assert out.stderr.count("Traceback (most recent call last)") == 1, out.stderr
    assert out.stderr.rstrip().splitlines()[-1] == "RuntimeError: planted bug"
    assert "AttributeError" not in out.stderr and "During handling" not in out.stderr

