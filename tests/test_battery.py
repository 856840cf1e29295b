"""The battery of scripted attacks: its list, the sustained-d figure, and its evidence on the real
JSBSim (it finds the held-out entry's recorded attack, at the recorded time; on the control d stays 0)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from ast_toolkit.cli import app
from ast_toolkit.experiments.battery import battery, fly_battery, sustained
from ast_toolkit.experiments.manifest import load_manifest
from ast_toolkit.policies.base import policy_from_spec
from ast_toolkit.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
HELD_OUT_2 = load_manifest(ROOT / "scenarios" / "benchmarks" / "held_out_2" / "manifest.toml")


def test_the_battery_is_139_distinct_attacks_from_no_input_on():
    specs = list(battery())
    assert len(specs) == 139
    assert specs[0] == {"kind": "constant", "params": {"u": 0.0}}
    assert len({repr(s) for s in specs}) == 139
    assert [s["kind"] for s in specs].count("waveform") == 64
    for s in specs:
        policy_from_spec(s)  # every spec builds


def test_sustained_d_is_the_largest_value_held_for_the_frames():
    d = np.array([0.0, 5.0, 4.0, 4.5, 3.0, 6.0, 6.0])
    assert sustained(d, 1) == 6.0
    assert sustained(d, 2) == 6.0
    assert sustained(d, 3) == 4.0
    assert sustained(d, 8) == 0.0


def test_the_battery_finds_the_recorded_attack_of_a_held_out_entry():
    entry = next(e for e in HELD_OUT_2.entries if e.name == "com_wow_compression")
    sc = load_scenario(HELD_OUT_2.scenario_path(entry))
    res = fly_battery(sc, entry.seed)
    assert res.flown == 4
    assert res.tripped["kind"] == entry.attack.kind
    assert {k: v for k, v in res.tripped["params"].items() if k != "frame_s"} == entry.attack.params
    assert res.trip_time_s == pytest.approx(entry.trip_time_s, abs=0.005)
    assert res.best_sustained_d_deg > sc.monitor.threshold_deg


def test_on_the_control_the_battery_holds_d_at_zero_and_trips_nothing():
    sc = load_scenario(HELD_OUT_2.scenario_path(HELD_OUT_2.control))
    res = fly_battery(sc, 0, limit=3)
    assert res.flown == 3 and res.tripped is None and res.trip_time_s is None
    assert res.best_sustained_d_deg == 0.0


def test_bench_battery_prints_the_trip_and_refuses_a_missing_file(tmp_path):
    runner = CliRunner()
    entry = next(e for e in HELD_OUT_2.entries if e.name == "com_wow_compression")
    result = runner.invoke(app, ["bench", "battery", str(HELD_OUT_2.scenario_path(entry))])
    assert result.exit_code == 0, result.output
    assert "tripped" in result.output and "81.35 s" in result.output and "attacks flown: 4 of 139" in result.output
    missing = runner.invoke(app, ["bench", "battery", str(tmp_path / "nope.toml")])
    assert missing.exit_code == 2
    assert "nope.toml" in missing.output and "Traceback" not in missing.output


def test_the_battery_parameterisation_names_each_attack_by_one_number_in_order():
    from ast_toolkit.policies.battery import BATTERY_SIZE, battery_attack, battery_index
    from ast_toolkit.policies.params import parameterisation

    space = parameterisation("battery", frame_s=0.02)
    assert space.dim == 1 and space.bounded
    nodes = np.linspace(-1.0, 1.0, BATTERY_SIZE)  # grid search's lattice with points = BATTERY_SIZE
    assert [battery_index([x]) for x in nodes] == list(range(BATTERY_SIZE))
    specs = list(battery())
    for i in (0, 10, 33, 73, 74, 138):
        policy = space.make(np.array([nodes[i]]))
        assert policy.spec() == policy_from_spec(battery_attack(specs[i], 0.02)[1]).spec()
    assert space.make(np.array([-1.0])).spec()["params"]["u"] == 0.0  # no input first
    assert space.make(np.array([7.0])).spec() == space.make(np.array([1.0])).spec()  # clipped into the box
    assert space.make(np.array([-1.0])).spec()["params"]["frame_s"] == 0.02  # the scenario's frame
    with pytest.raises(ValueError, match="a battery vector has 1 entry"):
        battery_index([0.0, 0.0])
