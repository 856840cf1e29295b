"""``bench pca``: the study's PCA views beside an attacker's failures (ast_toolkit/experiments/pca.py)."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from ast_toolkit.campaign import Campaign
from ast_toolkit.cli import app
from ast_toolkit.evaluation.local import SerialEvaluator
from ast_toolkit.experiments.pca import PAPER, _view, attacker_pca, grouped_campaigns
from ast_toolkit.measures.mechanism import BOUNCE, HIGH_FREQUENCY, INTEGRATOR
from ast_toolkit.scenario import scenario_from_dict

runner = CliRunner()


def test_a_view_gives_three_shares_and_separates_apart_mechanisms():
    rng = np.random.default_rng(0)
    # Two directions place the mechanisms (the third feature is the sum of the first two).
    centres = {HIGH_FREQUENCY: np.r_[5.0, 0.0, 5.0], INTEGRATOR: np.r_[0.0, 5.0, 5.0], BOUNCE: np.r_[-5.0, -5.0, -10.0]}
    labels = [m for m in centres for _ in range(10)]
    x = np.stack([centres[m] + rng.normal(0.0, 0.3, 3) for m in labels])
    v = _view(x, labels)
    assert v.points == 30 and len(v.shares_pct) == 3
    assert v.shares_pct[0] >= v.shares_pct[1] >= v.shares_pct[2] > 0.0 and sum(v.shares_pct) <= 100.0 + 1e-9
    assert sum(v.shares_pct[:2]) > 95.0  # two directions hold the clusters
    assert v.silhouette is not None and v.silhouette > 0.8
    assert set(v.centroids) == set(centres)
    mixed = _view(rng.normal(0.0, 1.0, (30, 3)), labels)  # the same labels on noise: no separation
    assert mixed.silhouette is not None and abs(mixed.silhouette) < 0.2
    one = _view(x[:10], labels[:10])  # a single mechanism: nothing to separate
    assert one.silhouette is None


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> Path:
    """A folder of one campaign (RUNS/<scenario>/<attacker>/seed-0) whose first candidates are the
    tone's corners: the full-amplitude top-frequency corners at the largest delay trip the monitor."""
    root = tmp_path_factory.mktemp("runs")
    sc = scenario_from_dict({"name": "short", "aircraft": {"h_agl_ft": 200.0}, "campaign": {
        "agent": "portfolio", "episodes": 8, "trace_records_only": False,
        "params": {"arms": [{"agent": "cmaes", "policy": "tone", "corners": True}]}}})
    Campaign.start(sc, root / "short" / "portfolio" / "seed-0", SerialEvaluator(sc)).run()
    return root


def test_bench_pca_reads_campaigns_and_writes_the_side_by_side_table(runs, tmp_path):
    groups = grouped_campaigns([runs])
    assert list(groups) == ["portfolio"]
    row = attacker_pca("portfolio", groups["portfolio"])
    assert row.trips[HIGH_FREQUENCY] >= 2 and row.runs == 1
    assert 0 < row.states.points <= 20 * sum(row.trips.values())  # a trip in its first 20 frames has fewer
    result = runner.invoke(app, ["bench", "pca", str(runs), "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    md = (tmp_path / "pca.md").read_text()
    assert "| the study (ISSTA 2024) | - | - | 44.51 / 22.13 / 3.54 | - | 49.52 / 32.77 / 12.69 | - |" in md
    assert f"| portfolio | 1 | {row.trips[HIGH_FREQUENCY]} / 0 / 0 |" in md
    table = list(csv.DictReader(io.StringIO((tmp_path / "pca.csv").read_text())))
    assert [r["attacker"] for r in table] == ["portfolio"]
    assert float(table[0]["states_pc1_pct"]) == pytest.approx(row.states.shares_pct[0])
    # The two tripping corners (u = +-1 at the top frequency) have the same spectrum: no spread to project.
    assert row.spectra.shares_pct == [] and table[0]["spectra_pc1_pct"] == ""
    assert PAPER["spectra"][0] == 44.51


def test_bench_pca_refuses_a_missing_or_empty_folder_in_one_line(tmp_path):
    for args, msg in (([str(tmp_path / "absent")], "no such folder of run folders"),
                      ([str(tmp_path)], "no campaign folder")):
        result = runner.invoke(app, ["bench", "pca", *args])
        assert result.exit_code == 2 and msg in result.output and "Traceback" not in result.output
