"""Shared fixtures: the default scenario, a cache of episodes flown against the real JSBSim, and the
check that a campaign interrupted and resumed flies what an uninterrupted one flies."""

from __future__ import annotations

import os
import secrets
import shutil
import subprocess
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import pytest

from ast_toolkit.campaign import Campaign
from ast_toolkit.contract import Episode
from ast_toolkit.evaluation.local import SerialEvaluator
from ast_toolkit.policies import NOMINAL, ConstantPolicy
from ast_toolkit.runfolder import EpisodeRow, read_episodes
from ast_toolkit.scenario import Scenario, load_scenario
from ast_toolkit.sim.core import rollout

# Ray 2.61 runs with token authentication by default. Every Ray process of the suite (local instances,
# the test head, their clients) shares one token, set before anything starts Ray: a token read once
# from ~/.ray/auth_token by one test's local instance would not match another test's head.
os.environ.setdefault("RAY_AUTH_TOKEN", secrets.token_hex(32))

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_SCENARIO = ROOT / "scenarios" / "a320_landing.toml"


#: The example FMUs the committed scenarios name (scenarios/a320_landing_fmu.toml, scenarios/fmu_defects/).
EXAMPLE_FMUS = ("fmi2", "debounce_gt", "stale_q", "mode_prev_strut")


@pytest.fixture(scope="session", autouse=True)
def example_fmus() -> dict[str, Path]:
    """The example FMUs built where the committed scenarios name them (examples/fmu_pitch_law/build/,
    as its documented command builds them; CI builds them too): a test run from a clean checkout
    finds them. Built once a session; the same sources give the same bytes."""
    from .fmu_build import build_fmus

    return build_fmus(ROOT / "examples" / "fmu_pitch_law" / "build", EXAMPLE_FMUS)


@pytest.fixture(scope="session")
def scenario() -> Scenario:
    return load_scenario(DEFAULT_SCENARIO)


#: A short approach (200 ft, about 15 s to touchdown): the scenario of the quick campaign tests.
SHORT = {"name": "short", "aircraft": {"h_agl_ft": 200.0}}


@pytest.fixture(scope="session")
def nominal(scenario):
    return rollout(NOMINAL, scenario, 0)


@pytest.fixture(scope="session")
def scripted(scenario) -> Callable[[str, int], Episode]:
    """``scripted(kind, seed=0)``: the episode of the scripted attack ``kind`` (``bangbang``,
    ``integrator``, ``bounce``, ...) on the default scenario, flown once per session. Episodes are
    data: a test that needs to change one copies it first."""
    from ast_toolkit.policies.attacks import ATTACKS

    cache: dict[tuple[str, int], Episode] = {}

    def episode(kind: str, seed: int = 0) -> Episode:
        if (kind, seed) not in cache:
            cache[(kind, seed)] = rollout(ATTACKS[kind](), scenario, seed)
        return cache[(kind, seed)]

    return episode


@pytest.fixture(scope="session")
def nominal_max_delay(scenario):
    return rollout(ConstantPolicy(0.0, 1.0), scenario, 0)


@pytest.fixture
def resumed_flies_the_whole(tmp_path) -> Callable[..., list[str]]:
    """``check(short, episodes, part, files)``: fly ``short(episodes)`` (a scenario of that budget)
    in one go in ``tmp_path/whole``; fly ``short(part)`` in ``tmp_path/part``, then resume it there
    with the budget raised to ``episodes``; assert that candidates.jsonl holds ``episodes`` lines
    and that it and each of ``files`` read the same in both folders. Returns the uninterrupted
    campaign's candidates.jsonl lines (one JSON object per episode)."""

    def check(short: Callable[[int], Scenario], episodes: int, part: int, files: Sequence[str] = ()) -> list[str]:
        assert 0 < part < episodes
        whole = short(episodes)
        Campaign.start(whole, tmp_path / "whole", SerialEvaluator(whole)).run()
        first = short(part)
        Campaign.start(first, tmp_path / "part", SerialEvaluator(first)).run()
        Campaign.resume(tmp_path / "part", {"campaign.episodes": episodes}, SerialEvaluator(whole)).run()
        lines = [(tmp_path / d / "candidates.jsonl").read_text().splitlines() for d in ("whole", "part")]
        assert len(lines[0]) == episodes and lines[0] == lines[1]
        for name in files:
            assert (tmp_path / "part" / name).read_text() == (tmp_path / "whole" / name).read_text(), name
        return lines[0]

    return check


def episode_rows(run_dir: str | Path) -> list[EpisodeRow]:
    """The rows of a run folder's episodes.csv, as every reader of the package gets them."""
    return read_episodes(Path(run_dir))[0]


@pytest.fixture(scope="session")
def wheel(tmp_path_factory) -> Path:
    """The package built as a wheel from this checkout (once a session), as a user would install it."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    shutil.copytree(ROOT / "ast_toolkit", src / "ast_toolkit", ignore=shutil.ignore_patterns("__pycache__"))
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation",
                    "-w", str(tmp / "whl"), str(src)], check=True, capture_output=True)
    (built,) = (tmp / "whl").glob("ast_toolkit-*.whl")
    return built
