"""The report's figures (matplotlib, Agg), drawn to be read at their own size on the page.

Figures are drawn at ``FIGURE_DPI`` and shown at their pixel size (:data:`FIGURE_CSS_SCALE`), so
their smallest text is ``MIN_FONT_PT / 72 * FIGURE_DPI * FIGURE_CSS_SCALE`` px high on a
``PAGE_WIDTH_PX`` page (``data/figures.json`` records each figure's size, dpi, smallest font and
CSS width). Text read from a file goes through :func:`plain` (no mathtext).
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.text import Text  # noqa: E402

from ast_toolkit.analysis.features import loading_text  # noqa: E402
from ast_toolkit.contract import ORACLES  # noqa: E402
from ast_toolkit.measures.attribution import DISSIMILAR  # noqa: E402
from ast_toolkit.measures.mechanism import MECHANISMS  # noqa: E402
from ast_toolkit.traces import Trace  # noqa: E402

COLORS = {"high-frequency input": "#d62728", "integrator drift": "#1f77b4",
          "landing bounce / mode mismatch": "#2ca02c", DISSIMILAR: "#ff7f0e", "other": "#9467bd",
          "no failure": "#bbbbbb"}
#: Seconds of a representative's trace drawn before and after its trip (or first failure).
WINDOW_BEFORE_S = 3.0
WINDOW_AFTER_S = 0.5
FIGURE_DPI = 100
#: CSS pixels per figure pixel: figures are shown at their own size on the page.
FIGURE_CSS_SCALE = 1.0
MIN_FONT_PT = 9.0
PAGE_WIDTH_PX = 1000
_RC = {"font.size": 10.0, "axes.titlesize": 11.0, "axes.labelsize": 10.0, "xtick.labelsize": MIN_FONT_PT,
       "ytick.labelsize": MIN_FONT_PT, "legend.fontsize": MIN_FONT_PT, "figure.dpi": FIGURE_DPI}


@dataclass
class Figure:
    """A drawn figure: its PNG and what the page needs to show its text at a readable size."""

    png: bytes
    width_in: float
    height_in: float
    dpi: float
    min_font_pt: float

    @property
    def width_px(self) -> int:
        return int(round(self.width_in * self.dpi))

    @property
    def css_width_px(self) -> int:
        return int(round(self.width_px * FIGURE_CSS_SCALE))

    @property
    def min_text_px(self) -> float:
        """Height of the smallest text on the page, CSS px: points -> figure pixels -> CSS pixels."""
        return self.min_font_pt / 72.0 * self.dpi * self.css_width_px / self.width_px

    def record(self) -> dict[str, float]:
        return {"width_in": self.width_in, "height_in": self.height_in, "dpi": self.dpi,
                "png_width_px": self.width_px, "css_width_px": self.css_width_px,
                "min_font_pt": self.min_font_pt, "min_text_px": self.min_text_px}


def new_figure(width_in: float, height_in: float, rows: int = 1, **kw):
    """A figure of ``rows`` axes, inches, in the report's style (``subplots`` keywords in ``kw``)."""
    with plt.rc_context(_RC):
        return plt.subplots(rows, 1, figsize=(width_in, height_in), dpi=FIGURE_DPI, layout="constrained", **kw)


def png(fig) -> Figure:
    """Render ``fig`` at its own size (no tight crop: the PNG is width_in x dpi pixels wide)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=FIGURE_DPI)
    # After drawing, so that every tick label the axes made is counted.
    texts = [t for t in fig.findobj(Text) if t.get_visible() and t.get_text().strip()]
    min_pt = min((t.get_fontsize() for t in texts), default=MIN_FONT_PT)
    w, h = fig.get_size_inches()
    plt.close(fig)
    return Figure(buf.getvalue(), float(w), float(h), float(FIGURE_DPI), float(min_pt))


def plain(text: str) -> str:
    """Text read from a file, for a figure: no mathtext (a ``$`` is a dollar sign)."""
    return text.replace("$", r"\$")


def mechanism_group(mechanism: str) -> str:
    """The colour group of a mechanism: its name, ``dissimilar lanes`` for every parameter cause, or
    ``other``."""
    if mechanism.startswith(f"{DISSIMILAR}:"):
        return DISSIMILAR
    return mechanism if mechanism in COLORS else "other"


def scatter(points: list[tuple[np.ndarray, str, str]], title: str, var: np.ndarray,
            loadings: list[list[dict[str, Any]]], markers: dict[str, str]) -> Figure:
    """A PCA view: ``points`` are (2,) scores with their mechanism's colour group and run label,
    coloured by group and marked by run (``markers``: run label -> marker)."""
    with plt.rc_context(_RC):
        fig, ax = new_figure(8.0, 5.6)
        for mech in [*MECHANISMS[:-1], DISSIMILAR, MECHANISMS[-1], "no failure"]:
            for label, marker in markers.items():
                xy = np.array([p for p, m, lab in points if m == mech and lab == label])
                if len(xy):
                    ax.scatter(xy[:, 0], xy[:, 1], s=22, marker=marker, color=COLORS[mech], alpha=0.8,
                               label=plain(f"{mech}" + (f" ({label})" if len(markers) > 1 else "")))
        ax.set_xlabel(f"PC1 ({var[0]:.0%} of variance): {loading_text(loadings[0][:2])}")
        ax.set_ylabel(f"PC2 ({var[1]:.0%}): {loading_text(loadings[1][:2])}")
        ax.set_title(title)
        ax.grid(alpha=0.3)
        ax.legend(loc="best")
        return png(fig)


MODE_NAMES = ("FLIGHT", "FLARE", "GROUND")
#: The series of a mechanism figure and the columns of its data file (``threshold_deg`` and
#: ``delay_ms`` derived, the others the trace's columns).
SERIES = ("t_s", "d_deg", "threshold_deg", "com_order_deg", "mon_order_deg", "u_cmd_dps", "com_u_dps",
          "mon_u_dps", "delay_ms", "com_mode", "mon_mode", "com_integrator_deg", "mon_integrator_deg")
SERIES_UNITS = {"t_s": "s", "d_deg": "deg", "threshold_deg": "deg", "com_order_deg": "deg", "mon_order_deg": "deg",
                "u_cmd_dps": "deg/s", "com_u_dps": "deg/s", "mon_u_dps": "deg/s", "delay_ms": "ms",
                "com_mode": "0 FLIGHT, 1 FLARE, 2 GROUND", "mon_mode": "0 FLIGHT, 1 FLARE, 2 GROUND",
                "com_integrator_deg": "deg", "mon_integrator_deg": "deg"}


def mechanism_series(trace: Trace, t0_s: float, threshold_deg: float) -> dict[str, np.ndarray]:
    """The plotted series of a trace between ``t0_s - WINDOW_BEFORE_S`` and ``t0_s + WINDOW_AFTER_S``."""
    t = trace["t_s"]
    sel = (t >= t0_s - WINDOW_BEFORE_S) & (t <= t0_s + WINDOW_AFTER_S)
    out = {}
    for name in SERIES:
        if name == "threshold_deg":
            out[name] = np.full(int(sel.sum()), threshold_deg)
        elif name == "delay_ms":
            out[name] = trace["delay_s"][sel] * 1000.0
        else:
            out[name] = trace[name][sel]
    return out


def mechanism_figure(series: dict[str, np.ndarray], t0_s: float, title: str, t0_label: str) -> Figure:
    """Six panels around the trip: d and the threshold, both orders, u, the MON delay, both modes,
    both integrators; time in s on the shared x axis."""
    t = series["t_s"]
    with plt.rc_context(_RC):
        fig, axes = new_figure(9.0, 11.0, rows=6, sharex=True)
        ax = axes[0]
        ax.plot(t, series["d_deg"], color="k", lw=1.2, label="d")
        ax.plot(t, series["threshold_deg"], color="r", ls="--", lw=1, label="threshold")
        ax.set_ylabel("d, deg")
        ax.set_title(title)
        ax = axes[1]
        ax.plot(t, series["com_order_deg"], lw=1.1, label="COM order")
        ax.plot(t, series["mon_order_deg"], lw=1.1, ls="--", label="MON order")
        ax.set_ylabel("order, deg")
        ax = axes[2]
        ax.plot(t, series["u_cmd_dps"], color="0.3", lw=1.1, label="u command")
        ax.plot(t, series["com_u_dps"], lw=0.9, label="u as COM sampled")
        ax.plot(t, series["mon_u_dps"], lw=0.9, ls="--", label="u as MON sampled")
        ax.set_ylabel("u, deg/s")
        ax = axes[3]
        ax.plot(t, series["delay_ms"], color="tab:purple", lw=1.1, label="MON delay")
        ax.set_ylabel("MON delay, ms")
        ax = axes[4]
        ax.step(t, series["com_mode"], where="post", lw=1.3, label="COM mode")
        ax.step(t, series["mon_mode"], where="post", lw=1.3, ls="--", label="MON mode")
        ax.set_yticks(range(len(MODE_NAMES)), MODE_NAMES)
        ax.set_ylim(-0.3, 2.3)
        ax.set_ylabel("mode")
        ax = axes[5]
        ax.plot(t, series["com_integrator_deg"], lw=1.1, label="COM integrator")
        ax.plot(t, series["mon_integrator_deg"], lw=1.1, ls="--", label="MON integrator")
        ax.set_ylabel("integrator, deg")
        ax.set_xlabel("simulated time, s")
        for ax in axes:
            ax.axvline(t0_s, color="r", lw=0.8, alpha=0.6)
            ax.grid(alpha=0.3)
            ax.legend(loc="upper left", ncols=3)
        axes[0].annotate(t0_label, (t0_s, 1.0), xycoords=("data", "axes fraction"), ha="right", va="top",
                         color="r", fontsize=MIN_FONT_PT)
        return png(fig)


def learning_curves_figure(curves: list[tuple[str, list[int], list[float]]], markers: dict[str, str],
                           threshold_deg: float | None, objective: str) -> Figure:
    """Best fitness against episodes, one line per run: ``curves`` is (run label, episodes, best
    fitness) per run; ``threshold_deg`` draws the trip threshold (None: not drawn)."""
    with plt.rc_context(_RC):
        fig, ax = new_figure(8.0, 4.2)
        for label, x, y in curves:
            ax.plot(x, y, marker=markers[label], ms=3, label=plain(label))
        if threshold_deg is not None:
            ax.axhline(threshold_deg, color="k", ls="--", lw=1, label=f"trip threshold {threshold_deg:g} deg")
        ax.set_xlabel("episodes")
        ax.set_ylabel(f"best fitness ({objective}" + (", deg)" if objective in ("sustained_d", "max_d") else
                                                      ", deg x frames)" if objective == "return" else ")"))
        ax.grid(alpha=0.3)
        ax.legend()
        return png(fig)


def oracle_counts_figure(counts: list[tuple[str, list[int]]]) -> Figure:
    """Episodes per oracle, one bar group per oracle of ``ORACLES``: ``counts`` is (run label,
    episodes per oracle) per run."""
    with plt.rc_context(_RC):
        fig, ax = new_figure(8.0, 3.8)
        width = 0.8 / len(counts)
        for i, (label, n) in enumerate(counts):
            ax.bar(np.arange(len(ORACLES)) + i * width, n, width, label=plain(label))
        ax.set_xticks(np.arange(len(ORACLES)) + 0.4 - width / 2, [o.replace("_", " ") for o in ORACLES])
        ax.set_ylabel("episodes")
        ax.legend()
        return png(fig)
