"""The features of the report's two PCA views of saved episodes, and the PCA itself.

* the **frequency spectrum of the action**: |FFT| of u (mean removed) summed in ``SPECTRUM_BANDS``
  log-spaced bands from 0.1 Hz to the Nyquist frequency, log-scaled, one point per trace;
* the **n = TOP_STATES most rewarding states**: the ``STATE_FEATURES`` at the frames of largest d,
  n points per trace.

Both are standardised before the PCA (:func:`pca_2d`); :func:`top_loadings` names what drives each
component.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from sklearn.decomposition import PCA

from ast_toolkit.traces import Trace

SPECTRUM_BANDS = 24
TOP_STATES = 20
TOP_LOADINGS = 3
STATE_FEATURES = ("h_agl_ft", "hdot_fps", "vc_kts", "theta_deg", "q_dps", "alpha_deg", "nz_g", "main_wow",
                  "com_mode", "mon_mode", "integrator_gap_deg", "u_cmd_dps", "delay_s")


def band_edges_hz(frame_s: float) -> np.ndarray:
    """The (SPECTRUM_BANDS + 1,) edges of the spectrum bands, Hz: 0.1 Hz to the Nyquist frequency."""
    return np.geomspace(0.1, 0.5 / frame_s, SPECTRUM_BANDS + 1)


def band_names(frame_s: float) -> list[str]:
    edges = band_edges_hz(frame_s)
    return [f"u {lo:.2g}-{hi:.2g} Hz" for lo, hi in zip(edges[:-1], edges[1:], strict=True)]


def action_spectrum(u: np.ndarray, frame_s: float) -> np.ndarray:
    """log(1 + |FFT|) of u (mean removed) summed in SPECTRUM_BANDS log-spaced bands, (bands,)."""
    if len(u) < 4:
        return np.zeros(SPECTRUM_BANDS)
    mag = np.abs(np.fft.rfft(u - u.mean())) / len(u)
    freq = np.fft.rfftfreq(len(u), frame_s)
    edges = band_edges_hz(frame_s)
    idx = np.clip(np.searchsorted(edges, freq, side="right") - 1, 0, SPECTRUM_BANDS - 1)
    bands = np.zeros(SPECTRUM_BANDS)
    np.add.at(bands, idx[freq >= edges[0]], mag[freq >= edges[0]])
    return np.log1p(100.0 * bands)


def top_states(trace: Trace, n: int = TOP_STATES) -> np.ndarray:
    """The STATE_FEATURES at the n frames of largest d, (n, features); a lane's mode or integrator
    that its law does not expose (NaN in the record) is 0."""
    d = trace["d_deg"]
    k = np.argsort(-d, kind="stable")[:n]
    cols = []
    for name in STATE_FEATURES:
        if name == "integrator_gap_deg":
            cols.append(np.abs(trace["com_integrator_deg"] - trace["mon_integrator_deg"])[k])
        else:
            cols.append(trace[name][k])
    return np.nan_to_num(np.stack(cols, axis=1), nan=0.0)


def pca_2d(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """2-D PCA of the standardised (points, features) ``x``: (points, 2) scores, (2,) explained-variance
    shares and (2, features) loadings; None with fewer than 3 points or no spread."""
    if len(x) < 3:
        return None
    std = x.std(axis=0)
    z = (x - x.mean(axis=0)) / np.where(std > 0, std, 1.0)
    if np.allclose(z, 0.0):
        return None
    pca = PCA(n_components=2, svd_solver="full").fit(z)
    return pca.transform(z), pca.explained_variance_ratio_, pca.components_


def top_loadings(components: np.ndarray, names: list[str], n: int = TOP_LOADINGS) -> list[list[dict[str, Any]]]:
    """For each component, its ``n`` largest loadings by magnitude: ``{"feature", "loading"}``."""
    out = []
    for comp in components:
        order = np.argsort(-np.abs(comp), kind="stable")[:n]
        out.append([{"feature": names[i], "loading": float(comp[i])} for i in order])
    return out


def loading_text(loadings: list[dict[str, Any]]) -> str:
    """Loadings as text: ``+0.40 mon_mode, -0.37 u 4.9-6.3 Hz``."""
    return ", ".join(f"{'+' if x['loading'] >= 0 else '-'}{abs(x['loading']):.2f} {x['feature']}" for x in loadings)
