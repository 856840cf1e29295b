"""``bench pca``: the ISSTA 2024 study's PCA figure, side by side, for the failures each attacker found.

Le Tolguenec et al., "Exploration-Driven Reinforcement Learning for Avionic System Fault Detection"
(ISSTA 2024), show the diversity of the failures their agents found with two PCAs: over the
frequency spectra of the actions, and over the n = 20 most rewarding states; the first three
components explain 44.51 / 22.13 / 3.54 % (spectra) and 49.52 / 32.77 / 12.69 % (states)
(:data:`PAPER`).

Here, per attacker, over the traced monitor trips of its campaigns (``RUNS/<scenario>/<attacker>/seed-<s>/``,
the layout of ``bench mechanisms``), the same two views on the report's features
(:mod:`ast_toolkit.analysis.features`: 24 log-band action spectra, one point per trip; the 13
state features at the 20 frames of largest d, twenty points per trip), standardised, with:

* the explained-variance shares of the first three components;
* how the mechanisms separate in the plane of the first two: each mechanism's centroid and the
  silhouette score of the mechanism labels (scikit-learn; -1 to 1, above 0.5 well apart, near 0
  overlapping), with at least two mechanisms of at least two points each.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from sklearn.decomposition import PCA
from sklearn.metrics import silhouette_score

from ast_toolkit.analysis.features import STATE_FEATURES, TOP_STATES, action_spectrum, top_states
from ast_toolkit.analysis.rundata import ReportError, load_run
from ast_toolkit.experiments.tables import csv_of
from ast_toolkit.fileio import atomic_write_text
from ast_toolkit.measures.mechanism import BOUNCE, HIGH_FREQUENCY, INTEGRATOR

#: The study's explained-variance shares of the first three components, %.
PAPER = {"spectra": (44.51, 22.13, 3.54), "states": (49.52, 32.77, 12.69)}
#: The mechanisms the views separate, in table order.
NAMED = (HIGH_FREQUENCY, INTEGRATOR, BOUNCE)
COMPONENTS = 3


class PcaError(ValueError):
    """Nothing to project: no run folder, or no traced trip of a named mechanism."""


@dataclass
class View:
    """One PCA view of one attacker's trips."""

    points: int
    shares_pct: list[float]
    """explained-variance shares of the first components, % (fewer when there are fewer points)"""
    centroids: dict[str, tuple[float, float]] = field(default_factory=dict)
    """mechanism -> (pc1, pc2) centroid"""
    silhouette: float | None = None


@dataclass
class AttackerPca:
    attacker: str
    runs: int
    trips: dict[str, int]
    """mechanism -> traced trips"""
    spectra: View
    states: View


def trips_of(run_dirs: Sequence[Path]) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(mechanism, action spectrum (bands,), top states (20, features)) of each traced monitor trip of
    a named mechanism in ``run_dirs``."""
    out = []
    for d in run_dirs:
        run = load_run(d)
        for trace in run.traces:
            f = run.findings.get(str(trace.path))
            if f is None or f.oracle != "monitor_trip" or f.mechanism not in NAMED:
                continue
            out.append((f.mechanism, action_spectrum(trace["action_u"], run.scenario.fcc.frame_s), top_states(trace)))
    return out


def _view(x: np.ndarray, labels: list[str]) -> View:
    std = x.std(axis=0)
    z = (x - x.mean(axis=0)) / np.where(std > 0, std, 1.0)
    n = min(COMPONENTS, len(z), z.shape[1])
    if len(z) < 2 or np.allclose(z, 0.0):
        return View(len(z), [])
    pca = PCA(n_components=n, svd_solver="full").fit(z)
    scores = pca.transform(z)[:, :2]
    view = View(len(z), [float(100.0 * s) for s in pca.explained_variance_ratio_])
    labels_a = np.array(labels)
    for m in NAMED:
        sel = labels_a == m
        if sel.any():
            view.centroids[m] = (float(scores[sel, 0].mean()), float(scores[sel, 1].mean()))
    counts = {m: int((labels_a == m).sum()) for m in set(labels)}
    if scores.shape[1] == 2 and sum(c >= 2 for c in counts.values()) >= 2 and len(counts) < len(z):
        keep = np.array([counts[x] >= 2 for x in labels])
        if len({x for x, k in zip(labels, keep, strict=True) if k}) >= 2:
            view.silhouette = float(silhouette_score(scores[keep], labels_a[keep]))
    return view


def attacker_pca(attacker: str, run_dirs: Sequence[Path]) -> AttackerPca:
    """Both views over the traced trips of ``run_dirs``.

    Raises:
        PcaError: no traced trip of a named mechanism.
        ReportError: a run folder that cannot be read (names the file).
    """
    trips = trips_of(run_dirs)
    if not trips:
        raise PcaError(f"{attacker}: no traced monitor trip of a named mechanism in "
                       f"{', '.join(str(d) for d in run_dirs) or 'no run folder'}")
    labels = [m for m, _, _ in trips]
    spectra = np.stack([s for _, s, _ in trips])
    states = np.concatenate([st for _, _, st in trips])
    state_labels = [m for m, _, st in trips for _ in range(len(st))]
    return AttackerPca(attacker, len(run_dirs), {m: labels.count(m) for m in NAMED},
                       _view(spectra, labels), _view(states, state_labels))


def campaign_label(run_dir: Path) -> str:
    """What flew a campaign: its attacker, the parameterisation and the parity input when set, and
    the hyper-parameters its scenario sets to a number, a string or a truth value
    (``ramp_kl (max_updates_per_generation=100)``, ``curiosity_es on mlp + parity``)."""
    run = load_run(run_dir)
    c = run.scenario.campaign
    label = str(run.info.get("agent", c.agent))
    if c.policy:
        label += f" on {c.policy}"
    if c.parity_input:
        label += " + parity"
    params = [f"{k}={str(v).lower() if isinstance(v, bool) else v}" for k, v in sorted(c.params.items())
              if isinstance(v, (bool, int, float, str))]
    return label + (f" ({', '.join(params)})" if params else "")


def grouped_campaigns(runs: Sequence[Path]) -> dict[str, list[Path]]:
    """The campaign folders ``RUNS/<scenario>/<attacker>/seed-<s>/`` (those with an episodes table) of
    each of ``runs``, grouped by :func:`campaign_label`, in order of first appearance."""
    groups: dict[str, list[Path]] = {}
    for root in runs:
        if not root.is_dir():
            raise PcaError(f"{root}: no such folder of run folders")
        for p in sorted(root.glob("*/*/seed-*/episodes.csv")):
            groups.setdefault(campaign_label(p.parent), []).append(p.parent)
    if not groups:
        raise PcaError(f"no campaign folder (<scenario>/<attacker>/seed-<s>/episodes.csv) under "
                       f"{', '.join(str(r) for r in runs)}")
    return groups


def _shares(v: View) -> str:
    return " / ".join(f"{s:.2f}" for s in v.shares_pct) if v.shares_pct else "-"


def _centroids(v: View) -> str:
    return "; ".join(f"{m.split(' ')[0]} ({x:+.2f}, {y:+.2f})" for m, (x, y) in v.centroids.items()) or "-"


def pca_markdown(rows: list[AttackerPca], command: str) -> str:
    """The side-by-side table, the study's row first."""
    lines = [
        "# The study's PCA views, side by side", "",
        f"Command: `{command}`", "",
        "Le Tolguenec et al., \"Exploration-Driven Reinforcement Learning for Avionic System Fault Detection\", "
        "ISSTA 2024: explained-variance shares of the first three components, PCA over the actions' frequency "
        f"spectra (one point per failure) and over the {TOP_STATES} most rewarding states of each failure. Here "
        "over each attacker's traced monitor trips of the three named mechanisms (its campaigns pooled), on the "
        f"report's features (24 log-band spectra of u; {len(STATE_FEATURES)} state features), standardised. "
        "Centroids: each mechanism's mean (PC1, PC2); silhouette: of the mechanism labels in the (PC1, PC2) "
        "plane (1 apart, 0 overlapping; `-` with fewer than two mechanisms of two points).", "",
        "| attacker | campaigns | trips (HF / integrator / bounce) | spectra: % of variance, PC1 / PC2 / PC3 | "
        "spectra: silhouette | states: % of variance, PC1 / PC2 / PC3 | states: silhouette |",
        "|---|---|---|---|---|---|---|",
        f"| the study (ISSTA 2024) | - | - | {' / '.join(f'{s:.2f}' for s in PAPER['spectra'])} | - | "
        f"{' / '.join(f'{s:.2f}' for s in PAPER['states'])} | - |",
    ]
    for r in rows:
        trips = " / ".join(str(r.trips[m]) for m in NAMED)
        sil = [f"{v.silhouette:.2f}" if v.silhouette is not None else "-" for v in (r.spectra, r.states)]
        lines.append(f"| {r.attacker} | {r.runs} | {trips} | {_shares(r.spectra)} | {sil[0]} | {_shares(r.states)} | "
                     f"{sil[1]} |")
    lines += ["", "Where the mechanisms sit (centroids in the plane of the first two components):", "",
              "| attacker | view | centroids (PC1, PC2) |", "|---|---|---|"]
    for r in rows:
        lines.append(f"| {r.attacker} | spectra | {_centroids(r.spectra)} |")
        lines.append(f"| {r.attacker} | states | {_centroids(r.states)} |")
    return "\n".join(lines) + "\n"


def pca_csv(rows: list[AttackerPca]) -> str:
    columns = ["attacker", "campaigns", *(f"trips_{m.split(' ')[0]}" for m in NAMED)]
    for view in ("spectra", "states"):
        columns += [f"{view}_pc{i + 1}_pct" for i in range(COMPONENTS)] + [f"{view}_silhouette"]
    out = []
    for r in rows:
        line = [r.attacker, r.runs, *(r.trips[m] for m in NAMED)]
        for v in (r.spectra, r.states):
            line += v.shares_pct + [None] * (COMPONENTS - len(v.shares_pct)) + [v.silhouette]
        out.append(dict(zip(columns, line, strict=True)))
    return csv_of(columns, out)


def write_pca_tables(out: Path, rows: list[AttackerPca], command: str) -> tuple[Path, Path]:
    out.mkdir(parents=True, exist_ok=True)
    md, csv_path = out / "pca.md", out / "pca.csv"
    atomic_write_text(md, pca_markdown(rows, command))
    atomic_write_text(csv_path, pca_csv(rows))
    return md, csv_path


__all__ = ["PAPER", "AttackerPca", "PcaError", "ReportError", "View", "attacker_pca", "pca_csv", "pca_markdown",
           "campaign_label", "grouped_campaigns", "trips_of", "write_pca_tables"]
