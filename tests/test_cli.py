from typer.testing import CliRunner

from ast_toolkit.cli import app

from .conftest import DEFAULT_SCENARIO

runner = CliRunner()


def test_help_on_every_command():
    for args in (["--help"], ["simulate", "--help"], ["bench", "--help"], ["bench", "sim", "--help"]):
        result = runner.invoke(app, args)
        assert result.exit_code == 0, args
        assert "Usage" in result.output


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


def test_bench_sim_prints_both_rates_and_their_ratio():
    result = runner.invoke(app, ["bench", "sim", str(DEFAULT_SCENARIO), "--episodes", "1", "--repeats", "1"])
    assert result.exit_code == 0, result.output
    assert "raw JSBSim" in result.output and "full environment" in result.output and "ratio" in result.output
