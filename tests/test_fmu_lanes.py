"""FMU lanes in the harness: the example C law as MON beside the built-in COM, against the real
simulator: equivalence, the planted defect, determinism across workers and Ray, traces that fly
again without the FMU file, and bad FMUs as one-line errors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from ast_toolkit.lanes import lane_law
from ast_toolkit.measures.attribution import attribute, factors_available
from ast_toolkit.policies import NOMINAL
from ast_toolkit.policies.attacks import BangBang, Bounce, Integrator
from ast_toolkit.scenario import ScenarioError, load_scenario
from ast_toolkit.sim.core import rollout
from ast_toolkit.sim.replay import replay_trace
from ast_toolkit.traces import read_trace, write_trace

from .conftest import ROOT
from .fmu_build import build_fmus, edit_fmu, sub_once

FMU_SCENARIO = ROOT / "scenarios" / "a320_landing_fmu.toml"
DEFECTS = ROOT / "scenarios" / "fmu_defects"
ATTACKS = {"bangbang": BangBang(), "integrator": Integrator(), "bounce": Bounce()}


def _bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a).view(np.uint64)


def _cli(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ast_toolkit.cli", *args], capture_output=True, text=True, cwd=cwd)


def _write(path: Path, data: dict) -> Path:
    path.write_text(tomli_w.dumps(data))
    return path


@pytest.fixture(scope="module")
def fmu_scenario():
    return load_scenario(FMU_SCENARIO)


def test_the_scenario_names_the_fmu_by_path_and_digest(fmu_scenario):
    mon = fmu_scenario.fcc.mon
    path = ROOT / "examples" / "fmu_pitch_law" / "build" / "pitch_law.fmu"
    assert Path(mon.fmu) == path.resolve()
    import hashlib

    assert mon.fmu_sha256 == hashlib.sha256(path.read_bytes()).hexdigest()
    law = lane_law(fmu_scenario, "mon")
    assert (law.identity.kind, law.identity.name, law.identity.version, law.identity.sha256) == (
        "fmu", law.identity.name, "2.0", mon.fmu_sha256)
    assert law.identity.guid and dict(law.capabilities) == {"snapshot": True, "force_mode": True}
    assert law.parameters["kp"] == 1.5 and law.parameters["ground_debounce_frames"] == 50


@pytest.mark.parametrize("attack", [pytest.param("nominal", marks=pytest.mark.slow), "bangbang", "integrator",
                                    pytest.param("bounce", marks=pytest.mark.slow)])
def test_the_c_fmu_mon_equals_the_built_in_mon_bit_for_bit(fmu_scenario, scripted, attack):
    policy = NOMINAL if attack == "nominal" else ATTACKS[attack]
    # No MON delay: the two implementations agree on every frame, d is exactly 0.
    nodelay = rollout(policy, fmu_scenario.with_updates({"fcc.max_delay_s": 0.0}), 0)
    assert nodelay.valid and float(np.max(nodelay["d_deg"])) == 0.0
    # With the delay: every column of every frame, and every event, as the built-in MON gives.
    flown = rollout(policy, fmu_scenario, 0)
    builtin = scripted(attack, 0) if attack != "nominal" else rollout(NOMINAL, load_scenario(
        ROOT / "scenarios" / "a320_landing.toml"), 0)
    assert flown.frames == builtin.frames
    assert np.array_equal(_bits(flown.data), _bits(builtin.data))
    assert [(e.time_s, e.kind, e.evidence) for e in flown.events] == [(e.time_s, e.kind, e.evidence)
                                                                       for e in builtin.events]


def test_the_planted_c_defect_trips_on_its_crafted_attack_and_is_explained_by_the_modes():
    control = load_scenario(DEFECTS / "control.toml")
    defect = load_scenario(DEFECTS / "debounce_gt.toml")
    assert float(np.max(rollout(Bounce(), control, 0)["d_deg"])) == 0.0
    ep = rollout(Bounce(), defect, 0)
    trip = ep.oracles["monitor_trip"]
    assert trip is not None and trip.time_s == pytest.approx(73.68, abs=0.01)
    a = attribute(ep.__getitem__, trip.time_s, defect, ep.trim_elevator_deg)
    assert a.mechanism == "landing bounce / mode mismatch" and a.cause == "modes" and a.causes[0].share > 0.9
    assert "COM GROUND and MON FLARE" in a.text
    assert set(a.skipped) == {"state:lane", "param:*"}  # built-in COM, C MON: two laws
    done, skipped = factors_available(defect)
    assert done == ("sample:u", "sample:q", "sample:wow", "modes") and skipped["param:*"] == "the lanes run different laws"


def test_a_doStep_that_fails_mid_episode_makes_it_invalid_never_a_finding(tmp_path, fmu_scenario):
    fault = build_fmus(tmp_path, ["fault_after_300"])["fault_after_300"]
    sc = load_scenario(_write(tmp_path / "fault.toml", {"name": "fault", "fcc": {"mon": {"fmu": str(fault)}}}))
    ep = rollout(NOMINAL, sc, 0)
    ev = ep.oracles["sim_fault"]
    assert not ep.valid and ep.invalid_reason == "lane_fault" and ev.evidence["lane"] == "mon"
    assert ev.evidence["frame"] == ep.frames == 300 and "doStep" in ev.evidence["message"]
    assert ep.oracles["monitor_trip"] is None


def test_a_trace_carries_its_fmu_and_replays_exactly_where_the_file_is_not(tmp_path, fmu_scenario):
    moved = tmp_path / "laws" / "mon.fmu"
    moved.parent.mkdir()
    moved.write_bytes(Path(fmu_scenario.fcc.mon.fmu).read_bytes())
    sc = load_scenario(_write(tmp_path / "s.toml", {"name": "moved", "aircraft": {"h_agl_ft": 200.0},
                                                     "fcc": {"mon": {"fmu": "laws/mon.fmu"}}}))
    assert sc.fcc.mon.fmu == str(moved)
    trace = write_trace(tmp_path / "t.mcap", rollout(BangBang(), sc, 0), sc, BangBang(), seed=0)
    moved.unlink()  # the FMU file is gone: the trace holds its bytes
    out = _cli(["replay", str(trace)], tmp_path)
    assert out.returncode == 0, out.stderr
    assert "replay identical bit for bit" in out.stdout
    tr = read_trace(trace)
    assert tr.lanes["mon"]["kind"] == "fmu" and tr.lanes["mon"]["sha256"] == sc.fcc.mon.fmu_sha256
    assert replay_trace(tr).identical


@pytest.mark.slow
def test_the_fmu_scenario_flies_the_same_episodes_with_one_and_two_workers(tmp_path):
    src = _write(tmp_path / "s.toml", {"name": "fmu", "aircraft": {"h_agl_ft": 200.0},
                                        "campaign": {"episodes": 6, "agent": "random"},
                                        "fcc": {"mon": {"fmu": str(ROOT / "examples" / "fmu_pitch_law" / "build"
                                                                  / "pitch_law.fmu")}}})
    tables = []
    for backend, workers in (("serial", 1), ("process", 1), ("process", 2)):
        out = _cli(["run", str(src), "--backend", backend, "--workers", str(workers), "--out",
                    str(tmp_path / f"{backend}{workers}")], tmp_path)
        assert out.returncode == 0, out.stderr
        tables.append((tmp_path / f"{backend}{workers}" / "episodes.csv").read_text())
    assert tables[0] == tables[1] == tables[2]
    info = json.loads((tmp_path / "process2" / "run.json").read_text())
    assert info["lanes"]["mon"]["kind"] == "fmu" and info["lanes"]["com"]["kind"] == "builtin"


@pytest.mark.slow
def test_the_fmu_scenario_flies_the_same_episodes_on_ray_without_the_file(tmp_path):
    pytest.importorskip("ray")
    fmu = tmp_path / "mon.fmu"
    fmu.write_bytes((ROOT / "examples" / "fmu_pitch_law" / "build" / "pitch_law.fmu").read_bytes())
    src = _write(tmp_path / "s.toml", {"name": "fmu", "aircraft": {"h_agl_ft": 200.0},
                                        "campaign": {"episodes": 6, "agent": "random"},
                                        "fcc": {"mon": {"fmu": "mon.fmu"}}})
    sc = load_scenario(src)
    from ast_toolkit.campaign import Campaign
    from ast_toolkit.evaluation.local import SerialEvaluator
    from ast_toolkit.evaluation.ray import RayEvaluator

    serial = Campaign.start(sc, tmp_path / "serial", SerialEvaluator(sc)).run()
    fmu.unlink()  # the campaign holds the bytes; the actors receive them, checked by digest: no shared file
    ray_eval = RayEvaluator(sc, workers=2)
    try:
        ray_run = Campaign.start(sc, tmp_path / "ray", ray_eval).run()
    finally:
        ray_eval.close()
    assert serial["episodes"] == ray_run["episodes"]
    assert (tmp_path / "serial" / "episodes.csv").read_text() == (tmp_path / "ray" / "episodes.csv").read_text()


def _bad_fmus(tmp_path: Path, good: Path) -> dict[str, tuple[Path, str]]:
    corrupt = tmp_path / "corrupt.fmu"
    corrupt.write_bytes(good.read_bytes()[:2000])
    return {
        "corrupt": (corrupt, "not an FMU"),
        "other platform": (edit_fmu(good, tmp_path / "win.fmu", rename=lambda n: n.replace("linux64", "win64")
                                    .replace(".so", ".dll")), "win64"),
        "missing variable": (edit_fmu(good, tmp_path / "missing.fmu",
                                      xml=sub_once(r'name="q_dps"', 'name="pitch_rate"')), "q_dps"),
        "mistyped variable": (edit_fmu(good, tmp_path / "typed.fmu", xml=sub_once(
            r'(<ScalarVariable name="u_dps"[^>]*>\s*)<Real[^/]*/>', r'\1<Integer/>')), "u_dps"),
    }


def test_a_bad_fmu_is_one_line_naming_the_file_and_the_cause_exit_2(tmp_path):
    good = ROOT / "examples" / "fmu_pitch_law" / "build" / "pitch_law.fmu"
    bad = _bad_fmus(tmp_path, good)
    for what, (fmu, cause) in bad.items():
        src = _write(tmp_path / f"{fmu.stem}.toml", {"name": "bad", "fcc": {"mon": {"fmu": fmu.name}}})
        for args in (["scenario", "check", str(src)], ["simulate", str(src), "--attack", "bangbang"]):
            out = _cli(args, tmp_path)
            lines = out.stderr.strip().splitlines()
            assert out.returncode == 2, (what, out.stderr)
            assert "Traceback" not in out.stderr and len(lines) == 1, (what, out.stderr)
            assert str(src) in lines[0] and fmu.name in lines[0] and cause in lines[0], (what, lines[0])
    # An FMU whose doStep fails from its first frame: refused before anything flies.
    fault = build_fmus(tmp_path, ["fault_after_0"])["fault_after_0"]
    src = _write(tmp_path / "fault0.toml", {"name": "bad", "fcc": {"mon": {"fmu": fault.name}}})
    for args in (["simulate", str(src), "--attack", "bangbang"], ["run", str(src), "--out", str(tmp_path / "r")]):
        out = _cli(args, tmp_path)
        lines = out.stderr.strip().splitlines()
        assert out.returncode == 2 and len(lines) == 1 and "Traceback" not in out.stderr, out.stderr
        assert str(src) in lines[0] and "MON lane's law" in lines[0] and "fault_after_0" in lines[0], lines[0]
        assert "doStep" in lines[0], lines[0]
    assert not (tmp_path / "r").exists()


def test_a_missing_fmu_or_another_digest_is_refused_when_the_scenario_loads(tmp_path):
    src = _write(tmp_path / "s.toml", {"name": "gone", "fcc": {"mon": {"fmu": "laws/none.fmu"}}})
    with pytest.raises(ScenarioError, match=r"key 'fcc.mon.fmu': value 'laws/none.fmu': FMU file not found"):
        load_scenario(src)
    good = ROOT / "examples" / "fmu_pitch_law" / "build" / "pitch_law.fmu"
    src = _write(tmp_path / "d.toml", {"name": "pinned", "fcc": {"mon": {"fmu": str(good), "fmu_sha256": "0" * 64}}})
    with pytest.raises(ScenarioError, match=r"fcc.mon.fmu_sha256.*has SHA-256"):
        load_scenario(src)


def test_bench_lanes_prints_the_equivalence_and_refuses_a_scenario_on_the_built_in_law(tmp_path):
    fmu = ROOT / "examples" / "fmu_pitch_law" / "build" / "pitch_law.fmu"
    src = _write(tmp_path / "s.toml", {"name": "fmu", "aircraft": {"h_agl_ft": 200.0}, "fcc": {"mon": {"fmu": str(fmu)}}})
    out = _cli(["bench", "lanes", str(src)], tmp_path)
    assert out.returncode == 0, out.stderr
    rows = [line for line in out.stdout.splitlines() if "bit for bit" in line]
    assert [r.split()[0] for r in rows] == ["nominal", "bangbang", "integrator", "bounce"]
    assert all(r.endswith("bit for bit: yes") and "max d without delay 0 deg" in r for r in rows), out.stdout
    plain = _write(tmp_path / "p.toml", {"name": "plain"})
    out = _cli(["bench", "lanes", str(plain)], tmp_path)
    assert out.returncode == 2 and "both lanes run the built-in law" in out.stderr


def test_a_variable_map_and_start_values_fly_as_the_built_in_law_with_the_same_parameters(tmp_path):
    good = ROOT / "examples" / "fmu_pitch_law" / "build" / "pitch_law.fmu"
    renamed = edit_fmu(good, tmp_path / "renamed.fmu", xml=sub_once(r'name="q_dps"', 'name="pitch_rate"'))
    fmu = _write(tmp_path / "fmu.toml", {"name": "m", "aircraft": {"h_agl_ft": 200.0}, "fcc": {"mon": {
        "fmu": renamed.name, "variables": {"q_dps": "pitch_rate"}, "start": {"ground_debounce_frames": 12,
                                                                            "kp": 1.6}}}})
    builtin = _write(tmp_path / "b.toml", {"name": "m", "aircraft": {"h_agl_ft": 200.0},
                                           "fcc": {"mon": {"ground_debounce_frames": 12, "kp": 1.6}}})
    a, b = rollout(Bounce(), load_scenario(fmu), 0), rollout(Bounce(), load_scenario(builtin), 0)
    assert a.frames == b.frames and np.array_equal(_bits(a.data), _bits(b.data))


def test_two_fmu_lanes_of_one_law_are_attributed_with_the_state_and_parameter_factors(tmp_path):
    good = str(ROOT / "examples" / "fmu_pitch_law" / "build" / "pitch_law.fmu")
    sc = load_scenario(_write(tmp_path / "two.toml", {"name": "two", "aircraft": {"h_agl_ft": 200.0}, "fcc": {
        "max_delay_s": 0.0, "com": {"fmu": good}, "mon": {"fmu": good, "start": {"kp": 0.3}}}}))
    done, skipped = factors_available(sc)
    assert done == ("sample:u", "sample:q", "sample:wow", "modes", "state:lane", "param:*") and not skipped
    ep = rollout(BangBang(1.0, 20, -1.0), sc, 0)  # a 2.5 Hz square wave: kp alone parts the lanes
    trip = ep.oracles["monitor_trip"]
    assert trip is not None
    a = attribute(ep.__getitem__, trip.time_s, sc, ep.trim_elevator_deg)
    assert a.cause == "param:kp" and a.causes[0].share == 1.0 and not a.skipped
    assert {c.key for c in a.causes} == {"sample:u", "sample:q", "sample:wow", "modes", "state:lane", "param:kp"}
