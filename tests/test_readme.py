"""The README teaches what works: its set-up commands are the ones CI runs, and the attacker its
"Extending" section writes flies a campaign against the real simulator."""

import re

from ast_toolkit.agents.base import AGENTS
from ast_toolkit.campaign import Campaign
from ast_toolkit.evaluation.local import SerialEvaluator
from ast_toolkit.scenario import scenario_from_dict

from .conftest import ROOT, SHORT

README = (ROOT / "README.md").read_text()


def test_the_readme_is_a_newcomers_page_and_its_test_command_is_the_one_ci_runs():
    assert len(README.splitlines()) <= 300
    ci = (ROOT / ".ci" / "run").read_text()
    commands = re.findall(r"^python3 -m venv .*$", README, flags=re.M)
    assert len(commands) == 2 and commands[1].endswith(".venv/bin/python -m pytest -q")
    assert ".venv/bin/python -m pytest -q" in ci and "pip install torch==2.13.0" in ci


def test_the_attacker_of_the_extending_section_flies_a_campaign(tmp_path):
    extending = README[README.index("## Extending"):]
    code = re.search(r"```python\n(.*?)```", extending, flags=re.S).group(1)
    namespace: dict = {}
    exec(compile(code, "README.md (Extending)", "exec"), namespace)  # our own file, not user input
    try:
        assert "hill_climb" in AGENTS
        sc = scenario_from_dict({**SHORT, "campaign": {"agent": "hill_climb", "episodes": 3}})
        info = Campaign.start(sc, tmp_path / "run", SerialEvaluator(sc)).run()
        assert (info["status"], info["episodes"], info["agent"]) == ("finished", 3, "hill_climb")
        assert info["best_max_d_deg"] > 0.0
    finally:
        AGENTS.pop("hill_climb", None)
