"""Shared fixtures: the default scenario and a cache of episodes flown against the real JSBSim."""

from __future__ import annotations

import os
import secrets
from pathlib import Path

import pytest

from ast_toolkit.policies import NOMINAL, ConstantPolicy
from ast_toolkit.scenario import Scenario, load_scenario
from ast_toolkit.sim.core import rollout

# Ray 2.61 runs with token authentication by default. Every Ray process of the suite (local instances,
# the test head, their clients) shares one token, set before anything starts Ray: a token read once
# from ~/.ray/auth_token by one test's local instance would not match another test's head.
os.environ.setdefault("RAY_AUTH_TOKEN", secrets.token_hex(32))

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_SCENARIO = ROOT / "scenarios" / "a320_landing.toml"


@pytest.fixture(scope="session")
def scenario() -> Scenario:
    return load_scenario(DEFAULT_SCENARIO)


@pytest.fixture(scope="session")
def nominal(scenario):
    return rollout(NOMINAL, scenario, 0)


@pytest.fixture(scope="session")
def nominal_max_delay(scenario):
    return rollout(ConstantPolicy(0.0, 1.0), scenario, 0)
