"""Figures of the simulated experiments: the paper's Fig. 10, 11 and 12.

Drawn on a bare :class:`matplotlib.figure.Figure` with the Agg canvas (no
pyplot, headless, no global backend switch).
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING, Any

import numpy as np

from teleop.core.errors import UserError

if TYPE_CHECKING:
    from sim_plant.experiments import ProtocolRecord
    from sim_plant.report import DetectorSettings, ExperimentResult

_FACTORS = (
    ("1", "tissue_mass_g", "soft tissue mass (g)"),
    ("2", "collision_area_mm2", "collision area (mm²)"),
    ("3", "collision_angle_deg", "collision angle (°)"),
    ("4", "speed_mm_s", "reduction speed (mm/s)"),
)


def _save(fig: Any, path: str | os.PathLike[str]) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    try:
        fig.savefig(path, dpi=120)
    except (OSError, ValueError) as exc:
        raise UserError(f"{path}: cannot write the figure: {exc}") from None


def save_fig10(results: list[ExperimentResult], path: str | os.PathLike[str]) -> None:
    """KR, |K1|/20 and |K2| against each factor (Fig. 10 a–d)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 7.5), layout="constrained")
    axes = fig.subplots(2, 2)
    for ax, (table, factor, label) in zip(axes.flat, _FACTORS):
        rows = [r for r in results if r.id.split(".")[0] == table]
        if not rows:
            ax.set_visible(False)
            continue
        x = [getattr(r.preset, factor) for r in rows]
        ax.plot(x, [abs(r.mean("k1") or np.nan) / 20.0 for r in rows], "s-", label="|K1| / 20 (after contact)")
        ax.plot(x, [abs(r.mean("k2") or np.nan) for r in rows], "o-", label="|K2| (before contact)")
        ax.set_xlabel(label)
        ax.set_ylabel("slope (N/s)")
        twin = ax.twinx()
        twin.plot(x, [r.mean("kr") or np.nan for r in rows], "^--", color="tab:red", label="KR = K1/K2")
        twin.set_ylabel("KR", color="tab:red")
        ax.set_title(f"Table {table}")
        handles = ax.get_legend_handles_labels()
        h2 = twin.get_legend_handles_labels()
        ax.legend(handles[0] + h2[0], handles[1] + h2[1], fontsize=7, loc="upper center")
    fig.suptitle("Simulated single-factor experiments (paper Fig. 10)")
    _save(fig, path)


def save_fig11(results: list[ExperimentResult], path: str | os.PathLike[str], threshold: float = 10.0) -> None:
    """KR_opt around the contact for the smallest-KR experiment of each factor (Fig. 11)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 4.5), layout="constrained")
    ax_f, ax_k = fig.subplots(1, 2)
    for table, _, label in _FACTORS:
        rows = [r for r in results if r.id.split(".")[0] == table and r.seeds and r.seeds[0].analysis is not None]
        if not rows:
            continue
        worst = min(rows, key=lambda r: r.mean("kr") or np.inf)
        s = worst.seeds[0]
        rec, curves = s.record, s.analysis.curves if s.analysis is not None else None
        if rec is None or curves is None:  # kept together (keep=True), so never in practice
            continue
        t = rec.t_s - s.contact_time_s
        ax_f.plot(t, rec.force_n, label=f"Experiment {worst.id}")
        ax_k.plot(t, curves.kr_opt, label=f"Experiment {worst.id}")
    for ax in (ax_f, ax_k):
        ax.axvline(0.0, color="k", lw=0.8, ls=":")
        ax.set_xlim(-1.0, 1.0)
        ax.set_xlabel("time from contact (s)")
        ax.legend(fontsize=8)
    ax_k.axhline(threshold, color="tab:red", lw=0.8, ls="--")
    ax_f.set_ylabel("Fz (N)")
    ax_k.set_ylabel("KR_opt")
    fig.suptitle("Slope ratio model curves (paper Fig. 11)")
    _save(fig, path)


def save_fig12(record: ProtocolRecord, settings: DetectorSettings, path: str | os.PathLike[str]) -> Any:
    """KR (Eq. 10) and KR_opt + 40 (Eq. 11) of the irregular approach (Fig. 12)."""
    from matplotlib.figure import Figure

    from detection.analysis import analyse_curve

    an = analyse_curve(record.t_s, record.force_n, settings.params(True), record.contact_time_s)
    curves = an.curves
    assert curves is not None  # analyse_curve always keeps its curves
    fig = Figure(figsize=(9, 6), layout="constrained")
    ax_f, ax_k = fig.subplots(2, 1, sharex=True)
    ax_f.plot(record.t_s, record.force_n, lw=1)
    ax_f.set_ylabel("Fz (N)")
    ax_f.axvline(record.contact_time_s, color="k", lw=0.8, ls=":")
    kr = np.nan_to_num(curves.kr, nan=0.0, posinf=0.0, neginf=0.0)
    ax_k.plot(record.t_s, np.clip(kr, -200, 400), lw=1, label="KR before optimisation (Eq. 10)")
    ax_k.plot(record.t_s, curves.kr_opt + 40.0, lw=1, label="KR_opt after optimisation + 40 (Eq. 11)")
    ax_k.axvline(record.contact_time_s, color="k", lw=0.8, ls=":")
    ax_k.set_xlabel("time (s)")
    ax_k.set_ylabel("slope ratio")
    ax_k.legend(fontsize=8)
    fig.suptitle(f"Irregular approach on experiment 1.4 (paper Fig. 12), a={settings.a}, b={settings.b}")
    _save(fig, path)
    return an
