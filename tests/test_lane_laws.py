"""Lane laws behind the contract: the built-in law's capabilities, plug-ins found by entry point,
their parameters, faults, records and attribution, against the real simulator."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import ast_toolkit.lanes as lanes
from ast_toolkit.contract import Mode
from ast_toolkit.lanelaw import capabilities, registered_laws
from ast_toolkit.lanes import Lane, lane_law
from ast_toolkit.measures.attribution import attribute, factors_available
from ast_toolkit.policies import NOMINAL
from ast_toolkit.scenario import LaneParams, ScenarioError, scenario_from_dict
from ast_toolkit.sim.core import rollout
from ast_toolkit.sim.replay import replay_trace
from ast_toolkit.traces import TraceError, read_trace, write_trace

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "plugin_law"
SHORT = {"name": "short", "aircraft": {"h_agl_ft": 200.0}, "campaign": {"backend": "serial"}}

FAULTY = textwrap.dedent('''
    from ast_toolkit.lanelaw import LaneFault

    class FaultyLane:
        def __init__(self, params, frame_s):
            self.after, self.nan, self.k = params["after"], params["nan"], 0
        def reset(self, trim_order_deg):
            self.k, self.trim = 0, trim_order_deg
        def step(self, u_dps, q_dps, ra_ft, strut_ft):
            self.k += 1
            if self.k > self.after:
                if self.nan:
                    return float("nan")
                raise LaneFault(f"the law's solver diverged at frame {self.k - 1}")
            return self.trim
        def observe(self):
            return {}

    class FaultyLaw:
        version = "0.1"
        def validate(self, params):
            return {"after": int(params.get("after", 100)), "nan": bool(params.get("nan", False))}
        def create(self, params, frame_s):
            return FaultyLane(params, frame_s)

    LAW = FaultyLaw()
''')


@pytest.fixture(scope="module")
def plugins(tmp_path_factory) -> Path:
    """The example plug-in (examples/plugin_law) and a faulty one, registered through real entry points:
    a dist-info folder on sys.path, as an installed distribution has."""
    root = tmp_path_factory.mktemp("plugins")
    (root / "faulty_law.py").write_text(FAULTY)
    for dist, version, entries in (("ast_toolkit_example_law", "1.0.0", "pi_pitch = pi_pitch_law:LAW"),
                                   ("faulty_law", "0.1", "faulty = faulty_law:LAW")):
        info = root / f"{dist}-{version}.dist-info"
        info.mkdir()
        (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: {version}\n")
        (info / "entry_points.txt").write_text(f"[ast_toolkit.lane_laws]\n{entries}\n")
    sys.path[:0] = [str(root), str(EXAMPLE)]
    lanes._BUILDS.clear()
    yield root
    sys.path.remove(str(root))
    sys.path.remove(str(EXAMPLE))
    lanes._BUILDS.clear()


def _scenario(com: dict, mon: dict, **more) -> object:
    return scenario_from_dict({**SHORT, "fcc": {"com": com, "mon": mon}, **more})


def _cli(args: list[str], plugins: Path, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(plugins), str(EXAMPLE)])}
    return subprocess.run([sys.executable, "-m", "ast_toolkit.cli", *args], capture_output=True, text=True,
                          cwd=cwd, env=env)


# -- the built-in law and the contract --------------------------------------------------------------


def test_the_built_in_law_is_registered_and_has_every_capability():
    assert registered_laws()["pitch"].value == "ast_toolkit.lanes.pitch:PITCH_LAW"
    law = lane_law(scenario_from_dict(SHORT), "mon")
    assert law.builtin and law.identity.kind == "builtin" and law.identity.name == "pitch"
    assert dict(law.capabilities) == {"snapshot": True, "force_mode": True}
    assert law.signals == ("mode", "integrator_deg", "bias_deg", "flare_time_s", "wow_frames", "air_frames")


def test_the_built_in_lane_snapshots_restores_and_runs_a_forced_mode_sequence():
    rng = np.random.default_rng(3)
    samples = [(rng.normal(0, 3), rng.normal(0, 3), max(0.0, 80 - 0.1 * k), 0.5 if 500 < k < 560 else 0.0)
               for k in range(800)]
    lane = Lane(LaneParams(), 0.01)
    lane.reset(-1.5)
    first = [lane.step(*s) for s in samples[:400]]
    snap = lane.snapshot()
    rest = [lane.step(*s) for s in samples[400:]]
    lane.restore(snap)
    assert [lane.step(*s) for s in samples[400:]] == rest
    assert len(first) == 400
    # Forced to FLARE from FLIGHT at frame 0: the flare time restarts, the bias ramps, whatever the samples say.
    forced = Lane(LaneParams(), 0.01)
    forced.reset(-1.5)
    forced.force_mode(Mode.FLARE)
    for s in samples[:10]:
        forced.step(s[0], s[1], 1000.0, 0.0)
    assert forced.mode == Mode.FLARE and forced.flare_time_s == pytest.approx(0.1)
    forced.force_mode(None)
    forced.step(0.0, 0.0, 1000.0, 0.0)
    assert forced.mode == Mode.FLIGHT and forced.bias_deg == 0.0  # the mode logic again: FLARE exit above 100 ft


# -- plug-ins ---------------------------------------------------------------------------------------


def test_a_plug_in_is_found_by_its_entry_point_and_flies_both_lanes(plugins):
    sc = _scenario({"law": "pi_pitch"}, {"law": "pi_pitch"})
    law = lane_law(sc, "mon")
    assert law.identity.to_dict() == {"kind": "plugin", "name": "pi_pitch", "version": "1.0.0", "guid": "",
                                      "sha256": "", "source": "pi_pitch_law:LAW"}
    assert law.parameters == {"kff": 0.8, "kp": 1.5, "ki": 1.5, "order_min_deg": -25.0, "order_max_deg": 25.0}
    assert capabilities(law.create()) == {"snapshot": True, "force_mode": False}
    ep = rollout(NOMINAL, sc, 0)
    # Same law in both lanes and no MON delay (the nominal action): the lanes agree on every frame.
    assert ep.valid and ep.end_reason == "landed" and float(np.max(ep["d_deg"])) == 0.0
    assert np.isnan(ep["com_mode"]).all() and not np.isnan(ep["com_integrator_deg"]).any()
    assert ep.trim_elevator_deg is not None and ep["com_integrator_deg"][0] != 0.0
    from ast_toolkit.policies import ConstantPolicy

    skewed = rollout(ConstantPolicy(0.0, 1.0), sc, 0)  # MON 5 ms after COM: the skew alone parts them
    assert 0.0 < float(np.max(skewed["d_deg"])) < 4.0
    assert not any(e.kind.startswith("mode_") for e in ep.events)


def test_a_dissimilar_plug_in_parameter_trips_and_is_named_as_the_cause(plugins):
    sc = _scenario({"law": "pi_pitch"}, {"law": "pi_pitch", "params": {"kp": 0.3}})
    from ast_toolkit.policies.attacks import BangBang

    ep = rollout(BangBang(1.0, 20, -1.0), sc, 0)  # a 2.5 Hz square wave, MON with no delay: kp alone parts them
    trip = ep.oracles["monitor_trip"]
    assert trip is not None and trip.evidence["com_mode"] is None
    a = attribute(ep.__getitem__, trip.time_s, sc, ep.trim_elevator_deg)
    assert a.cause == "param:kp" and a.mechanism == "dissimilar lanes: kp" and a.causes[0].share == 1.0
    assert all(c.share == 0.0 for c in a.causes if c.key.startswith("sample:"))  # the samples are the same
    assert set(a.skipped) == {"modes"} and "(not evaluated: modes)" in a.text
    assert {c.key for c in a.causes} == {"sample:u", "sample:q", "sample:wow", "state:lane", "param:kp"}
    done, skipped = factors_available(sc)
    assert done == ("sample:u", "sample:q", "sample:wow", "state:lane", "param:*") and set(skipped) == {"modes"}
    # Without the trim the lanes started from, a contract-only replay cannot start: named, not guessed.
    from ast_toolkit.measures.attribution import ReplayMismatch

    with pytest.raises(ReplayMismatch, match="trim elevator"):
        attribute(ep.__getitem__, trip.time_s, sc)


def test_a_plug_in_lane_beside_the_built_in_one_is_attributed_from_the_samples_it_can(plugins):
    sc = _scenario({}, {"law": "pi_pitch"})
    done, skipped = factors_available(sc)
    assert done == ("sample:u", "sample:q", "sample:wow")
    assert skipped["state:lane"] == skipped["param:*"] == "the lanes run different laws"
    assert "cannot run a forced mode sequence" in skipped["modes"]


def test_a_lane_fault_or_a_non_finite_order_makes_the_episode_invalid_never_a_finding(plugins):
    for params, message in (({"after": 120}, "solver diverged at frame 120"), ({"after": 7, "nan": True}, "not finite")):
        sc = _scenario({}, {"law": "faulty", "params": params})
        ep = rollout(NOMINAL, sc, 0)
        assert not ep.valid and ep.invalid_reason == "lane_fault"
        fault = ep.oracles["sim_fault"]
        assert fault.evidence["lane"] == "mon" and message in fault.evidence["message"]
        assert ep.frames == fault.evidence["frame"] == params["after"]
        assert ep.oracles["monitor_trip"] is None


def test_law_keys_are_checked_in_the_scenario():
    with pytest.raises(ScenarioError, match=r"fcc.mon.kp.*key of the built-in law"):
        _scenario({}, {"law": "pi_pitch", "kp": 1.0})
    with pytest.raises(ScenarioError, match="a lane runs one law"):
        _scenario({}, {"law": "pi_pitch", "fmu": "x.fmu"})
    with pytest.raises(ScenarioError, match="params"):
        _scenario({}, {"params": {"kp": 1.0}})
    with pytest.raises(ScenarioError, match="needs"):
        _scenario({}, {"start": {"kp": 1.0}})


def test_an_unknown_law_or_a_refused_parameter_is_one_line_exit_2(plugins, tmp_path):
    for mon, expected in (({"law": "nolaw"}, "lane law 'nolaw' is not registered (entry-point group "
                                             "'ast_toolkit.lane_laws'; registered: 'faulty', 'pi_pitch', 'pitch')"),
                          ({"law": "pi_pitch", "params": {"gain": 2.0}},
                           "fcc.mon.params: lane law 'pi_pitch' refuses its parameters: key 'gain' is not a "
                           "parameter of pi_pitch")):
        path = tmp_path / "bad.toml"
        import tomli_w

        path.write_text(tomli_w.dumps({**SHORT, "fcc": {"mon": mon}}))
        out = _cli(["scenario", "check", str(path)], plugins, tmp_path)
        assert out.returncode == 2, out.stderr
        assert "Traceback" not in out.stderr and len(out.stderr.strip().splitlines()) == 1
        assert str(path) in out.stderr and expected in out.stderr.replace("\n", " ")


def test_run_json_and_traces_record_each_lane_and_a_replay_against_another_law_is_refused(plugins, tmp_path,
                                                                                          monkeypatch):
    import tomli_w

    path = tmp_path / "pi.toml"
    path.write_text(tomli_w.dumps({**SHORT, "campaign": {"backend": "serial", "episodes": 4, "agent": "random"},
                                   "fcc": {"com": {"law": "pi_pitch"}, "mon": {"law": "pi_pitch",
                                                                             "params": {"kp": 0.3}}}}))
    out = _cli(["run", str(path), "--out", str(tmp_path / "run")], plugins, tmp_path)
    assert out.returncode == 0, out.stderr
    info = json.loads((tmp_path / "run" / "run.json").read_text())
    assert info["lanes"]["mon"] == {"kind": "plugin", "name": "pi_pitch", "version": "1.0.0", "guid": "",
                                    "sha256": "", "source": "pi_pitch_law:LAW"}
    assert info["lanes"]["com"]["name"] == "pi_pitch"
    trace = tmp_path / "t.mcap"
    sc = _scenario({"law": "pi_pitch"}, {"law": "pi_pitch", "params": {"kp": 0.3}})
    from ast_toolkit.policies.attacks import BangBang

    write_trace(trace, rollout(BangBang(), sc, 0), sc, BangBang(), seed=0)
    tr = read_trace(trace)
    assert tr.lanes["mon"]["name"] == "pi_pitch" and tr.trim_elevator_deg is not None
    assert set(tr.signals) == {"com.integrator_deg", "mon.integrator_deg"}  # what the plug-in exposes
    assert np.array_equal(tr.signals["mon.integrator_deg"], tr["mon_integrator_deg"])
    assert replay_trace(tr).identical
    import pi_pitch_law

    monkeypatch.setattr(pi_pitch_law.PiLaw, "version", "2.0.0")
    lanes._BUILDS.clear()
    with pytest.raises(TraceError, match=r"recorded with COM running plug-in pi_pitch 1.0.0; this scenario's COM "
                                         r"runs plug-in pi_pitch 2.0.0 here: replay refused"):
        replay_trace(tr)
    lanes._BUILDS.clear()


@pytest.mark.slow
def test_a_plug_in_campaign_is_identical_with_one_and_two_worker_processes(plugins, tmp_path):
    import tomli_w

    path = tmp_path / "pi.toml"
    path.write_text(tomli_w.dumps({**SHORT, "campaign": {"episodes": 6, "agent": "random"},
                                   "fcc": {"com": {"law": "pi_pitch"}, "mon": {"law": "pi_pitch",
                                                                             "params": {"kp": 1.0}}}}))
    tables = []
    for workers in (1, 2):
        out = _cli(["run", str(path), "--backend", "process", "--workers", str(workers), "--out",
                    str(tmp_path / f"w{workers}")], plugins, tmp_path)
        assert out.returncode == 0, out.stderr
        tables.append((tmp_path / f"w{workers}" / "episodes.csv").read_text())
    assert tables[0] == tables[1] and len(tables[0].splitlines()) >= 7  # the header and a generation at least
