"""Figures: a record with its slope-ratio curve (like the paper's Fig. 11) and a sweep.

matplotlib is imported inside the functions and drawn with the Agg canvas on
a bare :class:`matplotlib.figure.Figure` (no pyplot, no global backend
switch), so this works headless and does not disturb a caller's matplotlib.
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

import numpy as np

from teleop.core.errors import UserError

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from detection.analysis import CurveAnalysis
    from detection.sweep import SweepResult


def _name(source: str | None) -> str:
    return os.path.basename(source) if source else "force curve"


def _save(fig: Figure, path: str | os.PathLike[str]) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    try:
        fig.savefig(path, dpi=120)
    except (OSError, ValueError) as exc:
        raise UserError(f"{path}: cannot write the figure: {exc}") from None


def detection_figure(analysis: CurveAnalysis) -> Figure:
    """Force (collision and detections marked) over KR_opt (threshold, target peak)."""
    from matplotlib.figure import Figure

    if analysis.curves is None:
        raise ValueError("the analysis holds no curves")
    t = analysis.t_s
    curves = analysis.curves
    p = analysis.params
    fig = Figure(figsize=(8.0, 6.0), layout="constrained")
    ax_force, ax_ratio = fig.subplots(2, 1, sharex=True)
    ax_force.plot(t, analysis.force_n, color="tab:blue", lw=1.0, label="force")
    how = analysis.collision_time_source
    for ax in (ax_force, ax_ratio):
        ax.axvline(
            analysis.collision_time_s,
            color="tab:gray",
            ls="--",
            lw=1.0,
            label=f"collision ({how}) {analysis.collision_time_s:.3f} s",
        )
    if analysis.detections:
        idx = np.array([d.index for d in analysis.detections])
        ax_force.plot(t[idx], analysis.force_n[idx], "v", color="tab:red", ms=8, label="detection")
        first = analysis.detections[0]
        ax_ratio.axvline(first.t_s, color="tab:red", lw=1.0, label=f"first detection {first.t_s:.3f} s")
    ax_force.set_ylabel("force Fz (N)")
    ax_force.legend(loc="best", fontsize="small")
    ax_force.grid(True, alpha=0.3)

    name = "KR_opt" if p.optimized else "KR"
    curve = curves.detection_curve(p.optimized)
    ax_ratio.plot(t, curve, color="tab:green", lw=1.0, label=name)
    ax_ratio.axhline(p.threshold, color="tab:red", ls=":", lw=1.0, label=f"threshold {p.threshold:g}")
    if p.optimized and curves.blanked.any():
        ax_ratio.fill_between(
            t, 0, 1, where=curves.blanked, transform=ax_ratio.get_xaxis_transform(),
            color="tab:orange", alpha=0.12, lw=0, label="blanked (|K_ba| < A)",
        )
    target = analysis.target_peak
    if target.target_index is not None:
        i = target.target_index
        ax_ratio.plot(t[i], curve[i], "o", mfc="none", color="k", label=f"target peak {curve[i]:.1f}")
    finite = curve[np.isfinite(curve)]
    if finite.size:
        top = max(float(finite.max()), p.threshold) * 1.1
        ax_ratio.set_ylim(min(0.0, float(finite.min())) * 1.1, top)
    ax_ratio.set_xlabel("time (s)")
    ax_ratio.set_ylabel(name)
    ax_ratio.legend(loc="best", fontsize="small")
    ax_ratio.grid(True, alpha=0.3)
    fig.suptitle(f"{_name(analysis.source)}: a={p.a}, b={p.b}, A={p.min_slope_n_s:g} N/s")
    return fig


def save_detection_plot(analysis: CurveAnalysis, path: str | os.PathLike[str]) -> None:
    """Write :func:`detection_figure` to ``path`` (format from the suffix)."""
    _save(detection_figure(analysis), path)


def sweep_figure(result: SweepResult) -> Figure:
    """Delay, DI and target peak against a, one line per b (Figs. 13-15)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11.0, 3.8), layout="constrained")
    axes = fig.subplots(1, 3)
    b_values = sorted({r.b for r in result.rows})
    panels = (
        ("peak_delay_s", "peak delay (s)", "time delay (Fig. 14)"),
        ("di", "DI", "instability degree (Fig. 15)"),
        ("vtp", "target peak", "target peak value (Fig. 13)"),
    )
    for ax, (attr, ylabel, title) in zip(axes, panels):
        for b in b_values:
            rows = sorted((r for r in result.rows if r.b == b), key=lambda r: r.a)
            values = [getattr(r, attr) for r in rows]
            ax.plot(
                [r.a for r in rows],
                [np.nan if v is None else v for v in values],
                "o-",
                label=f"b={b}",
            )
        ax.set_xlabel("a (samples)")
        ax.set_ylabel(ylabel)
        ax.set_title(title, fontsize="medium")
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize="small")
    fig.suptitle(f"{_name(result.source)}: collision {result.collision_time_s:.3f} s ({result.collision_time_source})")
    return fig


def save_sweep_plot(result: SweepResult, path: str | os.PathLike[str]) -> None:
    """Write :func:`sweep_figure` to ``path``."""
    _save(sweep_figure(result), path)
