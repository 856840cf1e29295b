"""The seeds' agents keep their earlier behaviour where their options are off: short campaigns of
Curiosity-ES (on the mlp, no parity input) and RAMP-KL (a trip terminal) on the real JSBSim fly
exactly the episodes they flew before the options existed (the sustained d of each episode, recorded
with that code and compared bit for bit)."""

from __future__ import annotations

import pytest

from ast_toolkit.campaign import Campaign
from ast_toolkit.evaluation.local import SerialEvaluator
from ast_toolkit.runfolder import read_episodes
from ast_toolkit.scenario import scenario_from_dict

TINY_RAMP = {"episodes_per_generation": 2, "learning_starts": 0, "critic_hidden": 32, "batch_size": 64,
             "max_updates_per_generation": 20, "classifier_hidden": 32, "classifier_batch": 64,
             "classifier_updates": 5}
#: Sustained d (deg) of each episode, as the attackers flew them before their options existed.
RECORDED = {
    "curiosity_es": [0.6079992291982972, 0.20395124836597237, 0.21550653706987166, 0.4888566180228757,
                     0.08931359521328464, 0.037008780261901464, 0.26959032616017176, 0.1525079631070989],
    "ramp_kl": [1.0391847704850896, 1.11312205415663, 1.9808889371864549, 1.6412095666211672,
                2.139581850756585, 1.4275250802995663],
}
CAMPAIGNS = {
    "curiosity_es": {"agent": "curiosity_es", "policy": "mlp", "parity_input": False, "params": {"population": 4}},
    "ramp_kl": {"agent": "ramp_kl", "params": {**TINY_RAMP, "trip_terminal": True}},
}


@pytest.mark.parametrize("agent", sorted(CAMPAIGNS))
def test_the_earlier_behaviour_reproduces_bit_for_bit(agent, tmp_path):
    sc = scenario_from_dict({"name": "short", "aircraft": {"h_agl_ft": 200.0},
                             "campaign": {**CAMPAIGNS[agent], "episodes": 6}})
    Campaign.start(sc, tmp_path / "run", SerialEvaluator(sc)).run()
    rows, _ = read_episodes(tmp_path / "run")
    assert [r.number("sustained_d_deg") for r in rows] == RECORDED[agent]
