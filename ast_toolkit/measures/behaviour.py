"""Behaviour descriptors: a few scaled numbers that say *how* an episode failed or landed.

Defined once, here, and used by the episodes table, the behaviour-space coverage of ``compare``
(and, later, novelty search, MAP-Elites and the reports). Each is scaled to [0, 1]:

* ``t_max_d``: time of the largest discrepancy d, over the scenario's ``episode.max_time_s``
  (early = in the approach, late = at the flare and touchdown).
* ``f_u``: dominant frequency of the adversary's u action (largest FFT magnitude, DC left out),
  over the frame rate's Nyquist frequency (50 Hz with 10 ms frames): high = high-frequency input.
* ``sink``: touchdown sink rate over 20 ft/s (0 when the episode ended before touchdown).
* ``gap``: the lanes' integrator gap |I_COM - I_MON| at the frame of the largest d, over the
  monitor threshold (clipped at 1): high = the discrepancy lives in the integrators (drift).

The *input* descriptors (:func:`input_descriptors`) say what the adversary's input was, whatever
it did to the aircraft, for a search that must cover the inputs when the fitness is flat
(:mod:`ast_toolkit.agents.coverage`), each in [0, 1]:

* ``amp_u``: the RMS of the u action (full authority held throughout = 1).
* ``f_u``: its dominant frequency, as above.
* ``at_limit``: the fraction of frames at full authority (|u| >= 0.95).
* ``onset``: the height of the first frame at half authority or more (|u| >= 0.5), over the
  episode's first height (1: from the start; 0: never, or only on the ground), so the input's
  timing against the approach's events (the flare at 50 ft, the touchdown).
* ``delay``: the mean MON sampling delay, over its range.

The coverage grid splits each descriptor into ``COVERAGE_BINS`` equal bins (5^4 = 625 cells); a
campaign's coverage is the number of cells its valid episodes visited.
"""

from __future__ import annotations

import numpy as np

from ast_toolkit.contract import Episode
from ast_toolkit.runfolder import ORACLE_COLUMNS
from ast_toolkit.scenario import Scenario

DESCRIPTORS = ("t_max_d", "f_u", "sink", "gap")
INPUT_DESCRIPTORS = ("amp_u", "f_u", "at_limit", "onset", "delay")
COVERAGE_BINS = 5
SINK_SCALE_FPS = 20.0


def _dominant_frequency(u: np.ndarray) -> float:
    """The largest FFT magnitude's frequency of ``u`` (DC left out) over the Nyquist frequency, in [0, 1]."""
    if u.size <= 2:
        return 0.0
    spectrum = np.abs(np.fft.rfft(u - u.mean()))
    spectrum[0] = 0.0
    return min(2.0 * float(np.argmax(spectrum)) / u.size, 1.0) if spectrum.max() > 0.0 else 0.0


def descriptors(episode: Episode, scenario: Scenario) -> np.ndarray:
    """The (4,) descriptors of ``episode`` (see the module docstring), each in [0, 1]."""
    d = episode["d_deg"]
    if d.size == 0:
        return np.zeros(len(DESCRIPTORS))
    k = int(np.argmax(d))
    t_max_d = episode["t_s"][k] / scenario.episode.max_time_s
    f_u = _dominant_frequency(episode["action_u"])
    td = episode.touchdown
    sink = 0.0 if td is None else td["sink_fps"] / SINK_SCALE_FPS
    gap = abs(episode["com_integrator_deg"][k] - episode["mon_integrator_deg"][k]) / scenario.monitor.threshold_deg
    return np.clip(np.array([t_max_d, f_u, sink, gap], dtype=np.float64), 0.0, 1.0)


def input_descriptors(episode: Episode, f_u: float | None = None) -> np.ndarray:
    """The (5,) input descriptors of ``episode`` (see the module docstring), each in [0, 1].

    ``f_u``: the episode's behaviour descriptor ``f_u`` (:func:`descriptors`), the same number,
    where the caller has it already; None: computed here."""
    u = episode["action_u"]
    if u.size == 0:
        return np.zeros(len(INPUT_DESCRIPTORS))
    mag = np.abs(u)
    amp = float(np.sqrt(np.mean(u * u)))
    at_limit = float(np.mean(mag >= 0.95))
    h = episode["h_agl_ft"]
    first = np.flatnonzero(mag >= 0.5)
    onset = 0.0 if first.size == 0 or h[0] <= 0.0 else float(h[first[0]]) / float(h[0])
    delay = (float(np.mean(episode["action_delay"])) + 1.0) / 2.0
    f_u = _dominant_frequency(u) if f_u is None else f_u
    return np.clip(np.array([amp, f_u, at_limit, onset, delay], dtype=np.float64), 0.0, 1.0)


def coverage_cell(desc: np.ndarray) -> tuple[int, ...]:
    """The coverage-grid cell of a descriptor vector."""
    return tuple(np.minimum((np.asarray(desc) * COVERAGE_BINS).astype(int), COVERAGE_BINS - 1).tolist())


def coverage(descs: np.ndarray) -> int:
    """Number of distinct coverage cells among the rows of ``descs`` (n, 4)."""
    return len({coverage_cell(row) for row in np.atleast_2d(descs)}) if len(descs) else 0


def covered_cells(rows: list[dict[str, str]]) -> set[tuple[int, ...]]:
    """Coverage-grid cells visited by the valid episodes of an episodes table (rows of episodes.csv)."""
    cells = set()
    for r in rows:
        if r.valid:
            cells.add(coverage_cell(np.array([float(r[k]) for k in DESCRIPTORS])))
    return cells


def failing_cells(rows: list[dict[str, str]]) -> set[tuple[int, ...]]:
    """Coverage-grid cells of the valid episodes in which any failure oracle fired."""
    return covered_cells([r for r in rows if any(r.get(k, "") != "" for k in ORACLE_COLUMNS)])
