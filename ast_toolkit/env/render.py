"""The environment's ``rgb_array`` render: a strip chart of the episode so far.

Three panels sharing the time axis: the discrepancy d against the monitor threshold, both lanes'
elevator orders, and the height above ground. Drawn with matplotlib's Agg canvas (no pyplot, no
display, no global state), one figure per environment, its lines updated in place on each call.
"""

from __future__ import annotations

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ast_toolkit.contract import COLUMN_INDEX

#: Image size of a render, pixels (width, height).
SIZE_PX = (640, 480)
_DPI = 100


class StripChart:
    """Draws the episode so far into an (H, W, 3) uint8 image.

    Args:
        threshold_deg: the monitor threshold drawn on the d panel, deg.
        max_time_s: the episode's time limit, s (the time axis never needs more).
    """

    def __init__(self, threshold_deg: float, max_time_s: float):
        self.threshold_deg = threshold_deg
        self.max_time_s = max_time_s
        w, h = SIZE_PX
        self.figure = Figure(figsize=(w / _DPI, h / _DPI), dpi=_DPI)
        self.figure.subplots_adjust(left=0.11, right=0.98, bottom=0.1, top=0.93, hspace=0.15)
        self.canvas = FigureCanvasAgg(self.figure)
        ax_d, ax_order, ax_h = self.figure.subplots(3, 1, sharex=True)
        self.axes = (ax_d, ax_order, ax_h)
        (self.line_d,) = ax_d.plot([], [], color="tab:red", lw=1.0, label="d")
        ax_d.axhline(threshold_deg, color="black", ls="--", lw=0.8, label="threshold")
        ax_d.set_ylabel("d, deg")
        ax_d.legend(loc="upper right", fontsize=8, ncols=2)
        (self.line_com,) = ax_order.plot([], [], color="tab:blue", lw=1.0, label="COM")
        (self.line_mon,) = ax_order.plot([], [], color="tab:orange", lw=1.0, label="MON")
        ax_order.set_ylabel("order, deg")
        ax_order.legend(loc="upper right", fontsize=8, ncols=2)
        (self.line_h,) = ax_h.plot([], [], color="tab:green", lw=1.0)
        ax_h.set_ylabel("height, ft")
        ax_h.set_xlabel("time, s")
        self.title = self.figure.suptitle("", fontsize=10)

    def draw(self, data: np.ndarray) -> np.ndarray:
        """Render the frames flown so far.

        Args:
            data: (T, len(COLUMNS)) array, the episode's rows (:attr:`Episode.data`); T may be 0.

        Returns:
            (480, 640, 3) uint8 RGB image.
        """
        c = COLUMN_INDEX
        t_s = data[:, c["t_s"]]
        d_deg = data[:, c["d_deg"]]
        com_deg, mon_deg = data[:, c["com_order_deg"]], data[:, c["mon_order_deg"]]
        h_ft = data[:, c["h_agl_ft"]]
        self.line_d.set_data(t_s, d_deg)
        self.line_com.set_data(t_s, com_deg)
        self.line_mon.set_data(t_s, mon_deg)
        self.line_h.set_data(t_s, h_ft)
        t_end_s = float(t_s[-1]) if t_s.size else 0.0
        ax_d, ax_order, ax_h = self.axes
        ax_d.set_xlim(0.0, min(self.max_time_s, max(1.0, t_end_s)))
        d_top_deg = max(1.5 * self.threshold_deg, 1.1 * float(d_deg.max(initial=0.0)))
        ax_d.set_ylim(-0.04 * d_top_deg, d_top_deg)  # d = 0 stays visible above the axis
        if t_s.size:
            lo = float(min(com_deg.min(), mon_deg.min()))
            hi = float(max(com_deg.max(), mon_deg.max()))
            pad = max(0.5, 0.1 * (hi - lo))
            ax_order.set_ylim(lo - pad, hi + pad)
            ax_h.set_ylim(0.0, max(10.0, 1.05 * float(h_ft.max())))
        self.title.set_text(f"t = {t_end_s:.2f} s, d = {float(d_deg[-1]) if d_deg.size else 0.0:.3f} deg")
        self.canvas.draw()
        return np.asarray(self.canvas.buffer_rgba())[:, :, :3].copy()
