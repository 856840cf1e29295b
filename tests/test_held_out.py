"""The mutation benchmark's held-out half (scenarios/benchmarks/held_out/manifest.toml): what it
covers that the tuning half does not, that each entry differs from the control in its planted keys
only, and its evidence on the real JSBSim (the crafted attack trips the entry at the recorded time and
leaves the control's d exactly 0)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ast_toolkit.experiments.manifest import LAW_FACTORS, check_manifest, load_manifest
from ast_toolkit.experiments.runner import scenario_differences
from ast_toolkit.sim.core import rollout

ROOT = Path(__file__).resolve().parents[1]
HELD_OUT_PATH = ROOT / "scenarios" / "benchmarks" / "held_out" / "manifest.toml"
TUNING = load_manifest(ROOT / "scenarios" / "benchmarks" / "mutants.toml")
HELD_OUT = load_manifest(HELD_OUT_PATH)
MUTANTS = [e for e in HELD_OUT.entries if e.role == "mutant"]
TRIPPABLE = [e for e in MUTANTS if e.trippable]


@pytest.fixture(scope="module")
def scenarios(example_fmus):
    """Every held-out entry's scenario (the FMU entry's example FMU is built by then)."""
    return check_manifest(HELD_OUT)


def test_the_halves_are_disjoint_and_share_the_control():
    assert TUNING.manifest.half == "tuning" and HELD_OUT.manifest.half == "held-out"
    tuning = {e.name for e in TUNING.entries if e.role == "mutant"}
    assert not tuning & {e.name for e in MUTANTS}
    assert not {TUNING.scenario_path(e) for e in TUNING.entries if e.role == "mutant"} & {
        HELD_OUT.scenario_path(e) for e in MUTANTS}
    assert HELD_OUT.scenario_path(HELD_OUT.control) == TUNING.scenario_path(TUNING.control)
    assert not [e for e in HELD_OUT.entries if e.role == "default"]


def test_held_out_covers_what_the_tuning_half_does_not():
    """At least 10 mutants: COM-side defects, two parameters off together, limiters near the
    envelope, a debounce a few frames off, a washout, a flare-exit threshold, and a defect no lane
    parameter expresses, in an FMU lane."""
    assert len(MUTANTS) >= 10
    assert all(e.lane == "mon" for e in TUNING.entries)
    assert len([e for e in MUTANTS if e.lane == "com"]) >= 3
    assert len([e for e in MUTANTS if len(e.factors) == 2]) >= 2
    keys = {f for e in MUTANTS for f in e.factors}
    for wanted in ("param:ground_washout_s", "param:flare_exit_ra_ft", "param:ground_debounce_frames",
                   "param:order_min_deg", "param:order_max_deg", "param:rate_limit_dps"):
        assert wanted in keys, wanted
    assert keys & set(LAW_FACTORS)
    assert len(TRIPPABLE) >= 8
    assert any(not e.trippable for e in MUTANTS)


def test_each_held_out_mutant_differs_from_the_control_by_its_planted_keys_only(scenarios):
    control = scenarios[HELD_OUT.control.name]
    for e in MUTANTS:
        diff = scenario_differences(control, scenarios[e.name])
        want = e.expected_keys()
        if want is None:  # a lane flying another law: its law keys only, in its own lane
            assert diff and all(k.startswith(f"fcc.{e.lane}.") for k in diff), e.name
            assert scenarios[e.name].fcc.lane_params(e.lane) == control.fcc.lane_params(e.lane)
        else:
            assert set(diff) == want, e.name
        other = "mon" if e.lane == "com" else "com"
        assert scenarios[e.name].fcc.lane_params(other) == control.fcc.lane_params(other), e.name


def test_untrippable_held_out_mutants_record_their_searches(scenarios):
    for e in MUTANTS:
        if not e.trippable:
            assert e.searches and e.note, e.name
            for s in e.searches:
                assert s.best_sustained_d_deg < scenarios[e.name].monitor.threshold_deg, e.name


@pytest.mark.slow  # full landings, one per mutant and the control
@pytest.mark.parametrize("entry", TRIPPABLE, ids=lambda e: e.name)
def test_crafted_attack_trips_its_held_out_mutant_and_not_the_control(entry, scenarios):
    sc = scenarios[entry.name]
    ep = rollout(entry.attack.policy(sc.fcc.frame_s), sc, entry.seed)
    trip = ep.oracles["monitor_trip"]
    assert trip is not None, entry.name
    assert trip.time_s == pytest.approx(entry.trip_time_s, abs=0.005)
    control = scenarios[HELD_OUT.control.name]
    cep = rollout(entry.attack.policy(control.fcc.frame_s), control, entry.seed)
    assert cep.oracles["monitor_trip"] is None
    assert np.all(cep["d_deg"] == 0.0)
