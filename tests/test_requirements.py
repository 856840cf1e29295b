"""Requirements in STL: the scenario tables, their errors, the oracles written as requirements against
the built-in oracles on real JSBSim episodes, the robustness objective and the run folder columns."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from ast_toolkit.campaign import Campaign
from ast_toolkit.cli import app
from ast_toolkit.contract import AIRCRAFT_COLUMNS, REQUIREMENT_EVENT
from ast_toolkit.evaluation.local import SerialEvaluator
from ast_toolkit.experiments.compare import first_falsification
from ast_toolkit.measures.objectives import OBJECTIVES
from ast_toolkit.policies import NOMINAL
from ast_toolkit.policies.attacks import ATTACKS
from ast_toolkit.requirements import RequirementError, Requirements, parse, signal_trace
from ast_toolkit.runfolder import EPISODE_COLUMNS, read_episodes
from ast_toolkit.scenario import ScenarioError, oracle_requirements, scenario_from_dict
from ast_toolkit.sim.core import rollout
from ast_toolkit.traces import read_trace, write_trace

from .conftest import DEFAULT_SCENARIO

runner = CliRunner()
ORACLE_OF = {"no_monitor_trip": "monitor_trip", "no_hard_landing": "hard_landing", "no_tail_strike": "tail_strike",
             "no_bounce": "bounce", "no_loss_of_control": "loss_of_control"}


def _oracles(sc) -> Requirements:
    return Requirements([(r["name"], r["formula"], r["description"]) for r in oracle_requirements(sc)])


# Scripted episodes that fire each oracle (seed 3), and what fires: (name, attack, its arguments,
# scenario updates, the oracles).
CASES = [
    ("nominal", None, {}, {}, set()),
    ("bounce, trip stops it", "bounce", {}, {}, {"monitor_trip", "bounce"}),
    ("push: hard landing", "constant", {"u": -1.0, "delay": -1.0, "start_s": 40.0},
     {"monitor.on_trip": "continue"}, {"hard_landing", "bounce"}),
    ("pull on the ground: tail strike", "constant", {"u": 1.0, "delay": -1.0, "start_s": 74.6},
     {"monitor.on_trip": "continue", "adversary.u_max_dps": 20.0}, {"tail_strike"}),
    ("pull up: loss of control", "constant", {"u": 1.0, "delay": -1.0, "start_s": 10.0},
     {"monitor.on_trip": "continue", "adversary.u_max_dps": 20.0}, {"loss_of_control"}),
]


@pytest.mark.parametrize(("label", "attack", "kwargs", "updates", "fired"), CASES, ids=[c[0] for c in CASES])
def test_the_oracles_as_requirements_give_the_oracles_verdicts(scenario, label, attack, kwargs, updates, fired):
    sc = scenario.with_updates(updates) if updates else scenario
    ep = rollout(NOMINAL if attack is None else ATTACKS[attack](**kwargs), sc, 3)
    assert {o for o in ORACLE_OF.values() if ep.oracles[o] is not None} == fired
    verdicts = _oracles(sc).evaluate_episode(ep)
    assert {ORACLE_OF[v.name] for v in verdicts if v.falsified} == fired
    for v in verdicts:
        if v.falsified:  # at the oracle's time, within a frame (the hard landing: the frame before contact)
            assert abs(v.time_s - ep.oracles[ORACLE_OF[v.name]].time_s) <= sc.fcc.frame_s + 1e-9, v
            assert v.decided_by
        else:
            assert v.time_s is None and v.robustness >= 0.0
    if "loss_of_control" in fired:  # seen only in the state after the last frame
        loc = next(v for v in verdicts if v.name == "no_loss_of_control")
        assert loc.time_s == pytest.approx(ep.terminal[AIRCRAFT_COLUMNS.index("t_s")])
        assert ep.terminal[AIRCRAFT_COLUMNS.index("theta_deg")] > 30.0 > ep["theta_deg"].max()
        assert loc.robustness == pytest.approx(30.0 - ep.terminal[AIRCRAFT_COLUMNS.index("theta_deg")])
        assert loc.decided_by == "theta_deg < 30"


def test_robustness_is_the_margin_of_the_worst_sample(nominal):
    """On the nominal episode: the numpy margins, with the terminal sample appended."""
    req = Requirements([("d", "always (d_deg < 4.0)", ""), ("ground_pitch", "always ((main_wow > 0.5) -> "
                        "(theta_deg < 11.5))", ""), ("lands", "always ((ra_ft < 50) -> eventually[0:15] (main_wow > 0.5))", ""),
                        ("never_low", "always (h_agl_ft > 100)", "")])
    v = {x.name: x for x in req.evaluate_episode(nominal)}
    term = dict(zip(AIRCRAFT_COLUMNS, nominal.terminal, strict=True))
    d = nominal["d_deg"]
    assert v["d"].robustness == pytest.approx(4.0 - max(d.max(), d[-1]))
    wow = np.append(nominal["main_wow"], term["main_wow"])
    theta = np.append(nominal["theta_deg"], term["theta_deg"])
    # p -> q is max(-p, q): airborne samples count with 11.5 - theta too, where it exceeds 0.5.
    expected = np.maximum(0.5 - wow, 11.5 - theta).min()
    assert v["ground_pitch"].robustness == pytest.approx(expected) and v["ground_pitch"].robustness > 0
    assert v["lands"].robustness > 0.0
    h = np.append(nominal["h_agl_ft"], term["h_agl_ft"])
    assert v["never_low"].robustness == pytest.approx(h.min() - 100.0) and v["never_low"].falsified
    first_low = float(np.append(nominal["t_s"], term["t_s"])[np.flatnonzero(h <= 100.0)[0]])
    assert v["never_low"].time_s == pytest.approx(first_low) and v["never_low"].decided_by == "h_agl_ft > 100"


def test_a_bounded_eventually_past_the_end_of_an_episode_is_falsified(scenario):
    """A trip cuts the episode short: nothing after the end can satisfy the eventually."""
    ep = rollout(ATTACKS["constant"](u=1.0, delay=-1.0, start_s=10.0),
                 scenario.with_updates({"adversary.u_max_dps": 20.0}), 3)
    end_s = float(ep.terminal[0])
    req = Requirements([("alive", f"always ((t_s > {end_s - 1.0:.2f}) -> eventually[0,2] (t_s > {end_s + 0.5:.2f}))", ""),
                        ("far", f"eventually[{end_s - 1.0:.2f},{end_s + 10.0:.2f}] (t_s > {end_s + 5.0:.2f})", ""),
                        ("after_end", f"always[{end_s + 1.0:.2f},{end_s + 2.0:.2f}] (t_s < 0)", "")])
    v = {x.name: x for x in req.evaluate_episode(ep)}
    # At the last sample the antecedent holds by 1 s and the window holds that sample alone: -0.5.
    assert v["alive"].robustness == pytest.approx(-0.5, abs=1e-6) and v["alive"].time_s == pytest.approx(end_s)
    assert v["far"].robustness == pytest.approx(end_s - (end_s + 5.0), abs=1e-6) and v["far"].falsified
    assert v["after_end"].robustness == 1.0e6  # a window wholly past the end: always holds


def test_a_trace_keeps_the_terminal_state_and_gives_the_same_verdicts(scenario, tmp_path):
    sc = scenario.with_updates({"adversary.u_max_dps": 20.0})
    ep = rollout(ATTACKS["constant"](u=1.0, delay=-1.0, start_s=10.0), sc, 3)
    path = write_trace(tmp_path / "t.mcap", ep, sc, ATTACKS["constant"](u=1.0, delay=-1.0, start_s=10.0), seed=3)
    tr = read_trace(path)
    np.testing.assert_array_equal(tr.terminal, ep.terminal)
    req = _oracles(sc)
    assert req.evaluate(tr.__getitem__, tr.terminal) == req.evaluate_episode(ep)
    assert req.evaluate_episode(tr.episode()) == req.evaluate_episode(ep)
    # Without it (an older trace) the formula sees only the frames: the loss of control is not there.
    assert not next(v for v in req.evaluate(tr.__getitem__, None) if v.name == "no_loss_of_control").falsified
    # The signal trace has one sample more than the frames: the terminal state's.
    rho = parse("always (t_s < 1000)").robustness_signal(signal_trace(tr.__getitem__, tr.terminal, ["t_s"]))
    assert rho.size == tr.frames + 1 and rho[-1] == pytest.approx(1000.0 - ep.terminal[0])


def _scenario_file(tmp_path, requirements, campaign=None):
    lines = []
    if campaign:
        lines.append("[campaign]")
        lines += [f"{k} = {json.dumps(v)}" for k, v in campaign.items()]
    for r in requirements:
        lines += ["[[requirements]]"] + [f"{k} = {json.dumps(v)}" for k, v in r.items()]
    path = tmp_path / "s.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize(("formula", "needle"), [
    ("always (d_deg < ", "column 17"),
    ("always (d_degs < 4.0)", "unknown signal 'd_degs' at column 9"),
    ("always[0:1 (d_deg < 4.0)", "does not parse"),
])
def test_a_bad_formula_is_one_line_naming_the_requirement_the_position_and_the_signals(tmp_path, formula, needle):
    path = _scenario_file(tmp_path, [{"name": "ok", "formula": "always (d_deg < 4.0)"},
                                     {"name": "bad_one", "formula": formula}])
    result = runner.invoke(app, ["scenario", "check", str(path)])
    assert result.exit_code == 2
    out = " ".join(result.output.split())
    assert "requirements.1.formula" in out and "requirement 'bad_one'" in out and needle in out, out
    assert "signals allowed" in out and "theta_deg" in out and "main_wow" in out
    assert "Traceback" not in result.output
    with pytest.raises(RequirementError) as err:
        parse(formula)
    assert err.value.column is not None


@pytest.mark.parametrize(("requirements", "campaign", "needle"), [
    ([{"name": "a", "formula": "always (d_deg < 4)"}, {"name": "a", "formula": "always (d_deg < 5)"}], None,
     "'a' is used twice"),
    ([], {"objective": "robustness"}, "needs at least one [[requirements]]"),
    ([{"name": "a", "formula": "always (d_deg < 4)"}], {"objective": "robustness", "requirement": "b"},
     "names no requirement"),
    ([{"name": "Bad-Name", "formula": "always (d_deg < 4)"}], None, "requirements.0.name"),
    ([{"name": "a", "formula": "always (d_deg < 4)", "colour": "red"}], None, "requirements.0.colour"),
])
def test_requirement_tables_are_checked(tmp_path, requirements, campaign, needle):
    path = _scenario_file(tmp_path, requirements, campaign)
    result = runner.invoke(app, ["scenario", "check", str(path)])
    assert result.exit_code == 2 and needle in " ".join(result.output.split()), result.output


def test_without_requirements_the_scenario_and_the_episodes_table_are_as_before(scenario):
    assert "requirements" not in scenario.to_dict() and "requirements" not in scenario.to_toml()
    with_reqs = scenario.with_updates({"requirements": [{"name": "a", "formula": "always (d_deg < 4)"}]})
    assert with_reqs.sim_key() == scenario.sim_key()
    assert scenario_from_dict(with_reqs.to_dict()).requirements == with_reqs.requirements
    with pytest.raises(ScenarioError):
        scenario.with_updates({"campaign.objective": "robustness"})


SHORT = {"name": "short", "aircraft": {"h_agl_ft": 200.0},
         "campaign": {"agent": "random", "episodes": 4, "params": {"population": 4}, "objective": "robustness",
                      "backend": "serial"},
         "requirements": [
             {"name": "d_small", "formula": "always (d_deg < 0.5)", "description": "a tight bound: falsified"},
             {"name": "no_tail_strike", "formula": "always ((main_wow > 0.5) -> (theta_deg < 11.5))"}]}


@pytest.mark.slow
def test_a_robustness_campaign_writes_the_requirement_columns_and_failures(tmp_path):
    sc = scenario_from_dict(json.loads(json.dumps(SHORT)))
    out = tmp_path / "run"
    Campaign.start(sc, out, SerialEvaluator(sc)).run()
    rows, names = read_episodes(out)
    assert tuple(names) == EPISODE_COLUMNS + ("req_d_small_rho", "req_d_small_s", "req_d_small_by",
                                              "req_no_tail_strike_rho", "req_no_tail_strike_s", "req_no_tail_strike_by")
    req = Requirements(sc.requirement_specs())
    for row in rows:
        rhos = [float(row["req_d_small_rho"]), float(row["req_no_tail_strike_rho"])]
        assert float(row["fitness"]) == -min(rhos)
        assert float(row["req_d_small_rho"]) == pytest.approx(0.5 - float(row["max_d_deg"]), abs=1e-12)
        assert (row["req_d_small_s"] != "") == (rhos[0] < 0) and (row["req_d_small_by"] != "") == (rhos[0] < 0)
    falsified = [r for r in rows if r["req_d_small_s"]]
    assert falsified, "the tight bound on d is falsified by some random episode"
    info = json.loads((out / "run.json").read_text())
    assert info["failures"] >= len(falsified)
    assert first_falsification(rows, ("d_small",)) == 1 + sorted(int(r["episode"]) for r in falsified)[0]
    # The traced failures carry the falsification as an event, and the oracle fitness agrees.
    traced = [r for r in falsified if r["trace"]]
    assert traced
    tr = read_trace(out / traced[0]["trace"])
    ev = [e for e in tr.events if e.kind == REQUIREMENT_EVENT and e.evidence["name"] == "d_small"]
    assert len(ev) == 1 and ev[0].time_s == float(traced[0]["req_d_small_s"])
    assert "requirement:d_small" in tr.metadata["failures"]
    ep = tr.episode()
    assert OBJECTIVES["robustness"](ep, sc) == pytest.approx(float(traced[0]["fitness"]))
    assert {v.name: v.robustness for v in req.evaluate_episode(ep)}["d_small"] == float(traced[0]["req_d_small_rho"])
    # The report lists them.
    result = runner.invoke(app, ["report", str(out), "--out", str(tmp_path / "rep")])
    assert result.exit_code == 0, result.output
    md = (tmp_path / "rep" / "summary.md").read_text()
    # Markdown viewers render HTML: the sub-formula's "<" is escaped in the prose (and reads "<").
    assert "## Requirements" in md and "requirement:d_small" in md and "decided by d_deg &lt; 0.5" in md


def test_the_default_scenario_documents_the_oracles_as_requirements(scenario):
    text = DEFAULT_SCENARIO.read_text()
    for r in oracle_requirements(scenario):
        assert f'# formula = "{r["formula"]}"' in text


@pytest.mark.slow
def test_compare_prints_the_arch_comp_table_for_requirements(tmp_path):
    data = json.loads(json.dumps(SHORT))
    data["campaign"].pop("backend")
    path = tmp_path / "short.toml"
    path.write_text(scenario_from_dict(data).to_toml())
    out = tmp_path / "cmp"
    result = runner.invoke(app, ["compare", str(path), "--agents", "random,cmaes", "--seeds", "2", "--budget", "4",
                                 "--workers", "1", "--out", str(out)])
    assert result.exit_code == 0, result.output
    with open(out / "compare_requirements.csv", newline="") as f:
        table = list(csv.DictReader(f))
    assert [(r["attacker"], r["requirement"]) for r in table] == [
        (a, n) for a in ("random", "cmaes") for n in ("d_small", "no_tail_strike", "any")]
    for r in table:
        efforts = []
        for s in range(2):
            rows = read_episodes(out / r["attacker"] / f"seed-{s}")[0]
            names = ("d_small", "no_tail_strike") if r["requirement"] == "any" else (r["requirement"],)
            if (e := first_falsification(rows, names)) is not None:
                efforts.append(e)
        assert int(r["falsified_seeds"]) == len(efforts) and float(r["falsification_rate"]) == len(efforts) / 2
        assert (r["episodes_to_falsify_median"] == "") == (not efforts)
        if efforts:
            assert float(r["episodes_to_falsify_mean"]) == np.mean(efforts)
            assert float(r["episodes_to_falsify_median"]) == np.median(efforts)
    assert any(r["requirement"] == "d_small" and r["falsified_seeds"] == "2" for r in table)
    md = (out / "compare.md").read_text()
    assert "## Requirements (ARCH-COMP falsification)" in md and "| random | d_small | 2/2 = 100% [" in md
    assert "ARCH-COMP falsification" in result.output
