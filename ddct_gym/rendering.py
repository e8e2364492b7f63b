"""Matplotlib pictures of a shift: traces in the style of the paper's Figs. 7 and 8."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

RAD_S_TO_RPM = 60.0 / (2.0 * np.pi)
TRACE_KEYS = ("time", "omega_e", "omega_cl1", "omega_cl2", "F1", "F2", "T_out", "T_cl1", "T_cl2", "jerk",
              "throttle", "v", "accel")


def shift_figure(traces: Mapping[str, Mapping[str, np.ndarray]], title: str = "", compact: bool = False) -> Figure:
    """Figure of one shift with one or more policies overlaid (``{label: trace arrays}``).

    Panels as the paper's Fig. 7/8: (a) clutch forces, (b) output torque, (c) speeds of
    engine and both clutch discs, (d) jerk, (e) throttle, (f) vehicle speed. ``compact``
    draws only forces, speeds and jerk (for ``render``).
    """
    panels = ["forces", "speeds", "jerk"] if compact else ["forces", "torque", "speeds", "jerk", "throttle", "speed"]
    rows = len(panels) if compact else 3
    cols = 1 if compact else 2
    fig, axes = plt.subplots(rows, cols, figsize=(6, 6) if compact else (11, 9), squeeze=False)
    axes = axes.T.ravel() if not compact else axes.ravel()
    for ax, panel in zip(axes, panels, strict=False):
        for k, (label, tr) in enumerate(traces.items()):
            t = tr["time"]
            color = f"C{k}"
            suffix = f" ({label})" if len(traces) > 1 else ""
            if panel == "forces":
                ax.plot(t, tr["F1"], color=color, label=f"F CL1{suffix}")
                ax.plot(t, tr["F2"], color=color, ls="--", label=f"F CL2{suffix}")
                ax.set_ylabel("engaging force (N)")
            elif panel == "torque":
                ax.plot(t, tr["T_out"], color=color, label=f"T_out{suffix}")
                ax.set_ylabel("output torque (N m)")
            elif panel == "speeds":
                ax.plot(t, tr["omega_e"] * RAD_S_TO_RPM, color=color, label=f"engine{suffix}")
                ax.plot(t, tr["omega_cl1"] * RAD_S_TO_RPM, color=color, ls="--", label=f"CL1 disc{suffix}")
                ax.plot(t, tr["omega_cl2"] * RAD_S_TO_RPM, color=color, ls=":", label=f"CL2 disc{suffix}")
                ax.set_ylabel("speed (rpm)")
            elif panel == "jerk":
                ax.plot(t, tr["jerk"], color=color, label=f"jerk{suffix}")
                ax.axhline(10, color="grey", lw=0.6, ls=":")
                ax.axhline(-10, color="grey", lw=0.6, ls=":")
                ax.set_ylabel("jerk (m/s$^3$)")
            elif panel == "throttle":
                ax.plot(t, 100 * tr["throttle"], color=color, label=f"throttle{suffix}")
                ax.set_ylabel("throttle (%)")
            elif panel == "speed":
                ax.plot(t, 3.6 * tr["v"], color=color, label=f"v{suffix}")
                ax.set_ylabel("vehicle speed (km/h)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    for ax in axes[-1:] if compact else (axes[2], axes[5]):
        ax.set_xlabel("time since shift command (s)")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


def render_rgb(infos: Sequence[Mapping[str, Any]]) -> np.ndarray:
    """RGB picture (H, W, 3 uint8) of a shift so far from its per-step info dicts, titled by its
    shift (speeds, clutch forces, jerk), for ``render``."""
    trace = {k: np.array([float(i[k]) for i in infos]) for k in TRACE_KEYS if infos and k in infos[0]}
    fig = shift_figure({"": trace}, title=infos[0]["shift"] if infos else "", compact=True)
    fig.canvas.draw()
    rgb = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    plt.close(fig)
    return rgb
