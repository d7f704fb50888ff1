"""Calibration kept apart from validation: fit on named cells of the paper, predict the rest.

The rig has seven free constants that no datasheet gives: the tissue
stiffness scale, its relaxation time, the softening per stretch cycle and the
free K-wire length of each of the four femurs. Each is fitted to exactly one
number of the paper (:data:`FITTED_CELLS`); everything else the paper reports
(:data:`PREDICTED_CELLS`, Table 5 before and after optimisation) is a
prediction, compared in :func:`calibration_report` and printed by
``fracture-teleop experiments --json`` under ``calibration``.

``python -m sim_plant.calibration`` re-runs the fit (realistic rig, seeds
0–2, a = b = 20; ≈ 1–2 min) and prints the constants that
:data:`sim_plant.experiments.CALIBRATION` holds.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from sim_plant.params import Calibration
from teleop.core.jsonable import finite_or_none


@dataclass(frozen=True, slots=True)
class Cell:
    """One number of the paper and how the simulation's value is computed from the results."""

    name: str
    paper: float
    source: str  #: where in the paper
    needs: tuple[str, ...]  #: experiments it needs
    value: Callable[[dict[str, Any]], float | None]


def _mean(results: dict[str, Any], pid: str, name: str) -> float | None:
    r = results.get(pid)
    return None if r is None else r.mean(name)


def _ratio(results: dict[str, Any], a: str, b: str, name: str) -> float | None:
    x, y = _mean(results, a, name), _mean(results, b, name)
    return None if x is None or y is None or y == 0 else x / y


def _median_vtp(results: dict[str, Any], pid: str) -> float | None:
    """VTP as the median over the seeds: the paper's is one realisation, and Eq. 11 can blank the
    collision peak itself when K2 is close to A (1.1: one seed in three, docs/sim_plant.md)."""
    r = results.get(pid)
    if r is None:
        return None
    vals = [s.vtp for s in r.seeds if s.vtp is not None]
    return float(np.median(vals)) if vals else None


def _abs(v: float | None) -> float | None:
    return None if v is None else abs(v)


def _vtp(pid: str) -> Cell:
    from sim_plant.experiments import PAPER_TABLE5

    def value(r: dict[str, Any]) -> float | None:
        return _median_vtp(r, pid)

    return Cell(f"VTP {pid}", PAPER_TABLE5[pid][1][2], "Table 5 (after optimisation)", (pid,), value)


def _vtp_ratio(a: str, b: str) -> Cell:
    from sim_plant.experiments import PAPER_TABLE5

    def value(r: dict[str, Any]) -> float | None:
        x, y = _median_vtp(r, a), _median_vtp(r, b)
        return None if x is None or y is None or y == 0 else x / y

    return Cell(f"VTP {a} / {b}", PAPER_TABLE5[a][1][2] / PAPER_TABLE5[b][1][2], "Table 5", (a, b), value)


def fitted_cells() -> list[Cell]:
    """The seven numbers the constants are fitted to, one per constant."""
    return [
        Cell("K2 1.1 (N/s)", 0.15, "Sec. 4.2 / Fig. 10a", ("1.1",), lambda r: _abs(_mean(r, "1.1", "k2"))),
        Cell("K2 1.6 / 1.1", 5.6, "Sec. 4.1 / Fig. 10a", ("1.1", "1.6"), lambda r: _ratio(r, "1.6", "1.1", "k2")),
        Cell("KR 4.5 / 4.1", 0.70, "Sec. 4.1 / Fig. 10d", ("4.1", "4.5"), lambda r: _ratio(r, "4.5", "4.1", "kr")),
        _vtp("1.1"), _vtp("2.1"), _vtp("3.3"), _vtp("4.1"),
    ]


def predicted_cells() -> list[Cell]:
    """Numbers of the paper nothing was fitted to (Table 5 peaks are reported per row separately)."""
    return [
        _vtp("1.3"), _vtp("1.5"), _vtp("2.3"), _vtp("3.1"), _vtp("4.3"), _vtp("4.5"),
        _vtp_ratio("2.3", "2.1"), _vtp_ratio("4.3", "4.1"), _vtp_ratio("4.5", "4.1"),
        Cell("KR 1.6 / 1.1", 0.157, "Sec. 4.1 / Fig. 10a", ("1.1", "1.6"), lambda r: _ratio(r, "1.6", "1.1", "kr")),
        Cell("KR 3.4 / 3.1", 2.7, "Sec. 4.1 / Fig. 10c", ("3.1", "3.4"), lambda r: _ratio(r, "3.4", "3.1", "kr")),
    ]


def _cell_json(c: Cell, results: dict[str, Any]) -> dict[str, Any] | None:
    if not all(p in results for p in c.needs):
        return None
    v = c.value(results)
    sim = float(v) if v is not None and math.isfinite(v) else None
    return {"cell": c.name, "source": c.source, "paper": c.paper, "sim": sim,
            "ratio": sim / c.paper if sim is not None else None}


def table5_peaks(results: dict[str, Any]) -> list[dict[str, Any]]:
    """Table 5's interference peaks per row: predictions (nothing is fitted to them)."""
    from sim_plant.experiments import PAPER_TABLE5

    rows = []
    for pid, (before, after) in PAPER_TABLE5.items():
        r = results.get(pid)
        if r is None:
            continue
        mip_raw = float(np.median([s.mip_raw for s in r.seeds]))
        rows.append({
            "id": pid,
            "before": {"paper_nip": before[0], "paper_mip": before[1],
                       "sim_nip_per_seed": [s.nip_raw for s in r.seeds],
                       "sim_mip_per_seed": [finite_or_none(s.mip_raw) for s in r.seeds],
                       "sim_mip_median": finite_or_none(mip_raw),
                       "mip_ratio": finite_or_none(mip_raw / before[1]) if before[1] > 0 else None},
            "after": {"paper_nip": after[0], "paper_mip": after[1],
                      "sim_nip_per_seed": [s.nip for s in r.seeds],
                      "sim_mip_per_seed": [finite_or_none(s.mip) for s in r.seeds]},
        })
    return rows


def calibration_report(results: dict[str, Any], constants: Calibration | None = None) -> dict[str, Any]:
    """Fitted cells, predicted cells (with ``ratio`` = sim / paper) and the Table 5 peaks."""
    fitted = [c for c in (_cell_json(c, results) for c in fitted_cells()) if c is not None]
    predicted = [c for c in (_cell_json(c, results) for c in predicted_cells()) if c is not None]
    out: dict[str, Any] = {"fitted": fitted, "predicted": predicted, "table5_peaks": table5_peaks(results)}
    if constants is not None:
        out["constants"] = constants.to_json_dict()
    return out


def acceptance(results: dict[str, Any]) -> dict[str, Any]:
    """Issue 13's criteria over the ten Table 5 rows (a = b = 20, seeds as run).

    Per row: ``before`` = at least one interference peak in every seed's raw
    curve; MIP is the median over the seeds (one realisation each in the
    paper, so the typical one is compared); ``after`` = no seed has more than
    one interference peak or one at or above 10; VTP = mean over the seeds.
    """
    from sim_plant.experiments import PAPER_TABLE5

    rows = {pid: results[pid] for pid in PAPER_TABLE5 if pid in results}
    n_peak = sum(1 for r in rows.values() if all(s.nip_raw >= 1 for s in r.seeds))
    n_mip = 0
    n_vtp = 0
    after_ok = True
    for pid, r in rows.items():
        paper_mip = PAPER_TABLE5[pid][0][1]
        mip = float(np.median([s.mip_raw for s in r.seeds]))
        if paper_mip / 5.0 <= mip <= paper_mip * 5.0:
            n_mip += 1
        vtp = r.mean("vtp")
        if vtp is not None and 0.8 <= vtp / PAPER_TABLE5[pid][1][2] <= 1.25:
            n_vtp += 1
        if any(s.nip > 1 or s.mip >= 10.0 for s in r.seeds):
            after_ok = False
    ratios = {}
    for a, b in (("2.3", "2.1"), ("4.3", "4.1"), ("4.5", "4.1")):
        if a in rows and b in rows:
            sim = _ratio(results, a, b, "vtp")
            paper = PAPER_TABLE5[a][1][2] / PAPER_TABLE5[b][1][2]
            ratios[f"{a}/{b}"] = {"sim": sim, "paper": paper,
                                  "met": sim is not None and 0.8 <= sim / paper <= 1.25}
    return {
        "rows": len(rows),
        "before_rows_with_interference": n_peak, "before_met": n_peak >= 7,
        "before_rows_mip_within_x5": n_mip, "mip_met": n_mip >= 6,
        "after_at_most_one_peak_below_10": after_ok,
        "vtp_rows_within_0.8_1.25": n_vtp, "vtp_met": n_vtp >= 8,
        "uncalibrated_ratios": ratios, "ratios_met": all(v["met"] for v in ratios.values()),
    }


# fitting ----------------------------------------------------------------------


def _secant(f: Callable[[float], float], x0: float, x1: float, tol: float, iters: int = 8,
            lo: float = -math.inf, hi: float = math.inf) -> float:
    """Root of f by the secant method (f roughly monotone in x) kept in [lo, hi]; stops at ``tol`` in |f|."""
    f0 = f(x0)
    if abs(f0) <= tol:
        return x0
    best, best_f = x0, abs(f0)
    for _ in range(iters):
        x1 = min(max(x1, lo), hi)
        f1 = f(x1)
        if abs(f1) < best_f:
            best, best_f = x1, abs(f1)
        if abs(f1) <= tol or f1 == f0:
            break
        x0, x1, f0 = x1, x1 - f1 * (x1 - x0) / (f1 - f0), f1
    return best


def fit(start: Calibration, seeds: int = 3, passes: int = 2, log: Callable[[str], None] | None = None
        ) -> Calibration:
    """Fit the seven constants on :func:`fitted_cells` (realistic rig), one constant per cell."""
    from sim_plant.experiments import PAPER_EXPERIMENTS, PAPER_TABLE5, rig_params_for
    from sim_plant.report import DetectorSettings, run_experiments

    settings = DetectorSettings(a=20, b=20, min_slope_n_s=0.1, threshold=10.0)

    def run(cal: Calibration, ids: tuple[str, ...]) -> dict[str, Any]:
        res = run_experiments([PAPER_EXPERIMENTS[i] for i in ids], seeds=seeds, settings=settings,
                              params_for=lambda p: rig_params_for(p, calibration=cal))
        return {r.id: r for r in res}

    say = log or (lambda line: None)
    cal = start
    for _ in range(passes):
        # tissue stiffness (τ kept) on K2 of 1.1
        def k2_err(logk: float) -> float:
            r = run(replace(cal, k_tissue_n_per_m=math.exp(logk)), ("1.1",))
            return math.log(abs(r["1.1"].mean("k2") or 1e-9) / 0.15)
        lk = math.log(cal.k_tissue_n_per_m)
        cal = replace(cal, k_tissue_n_per_m=math.exp(_secant(k2_err, lk, lk - k2_err(lk), 0.005,
                                                             lo=math.log(30.0), hi=math.log(3000.0))))
        say(f"k_tissue {cal.k_tissue_n_per_m:.1f} N/m")

        def soft_err(sp: float) -> float:
            r = run(replace(cal, softening_per_cycle=min(max(sp, 0.0), 0.3)), ("1.1", "1.6"))
            return math.log((_ratio(r, "1.6", "1.1", "k2") or 1e-9) / 5.6)
        sp = cal.softening_per_cycle
        cal = replace(cal, softening_per_cycle=_secant(soft_err, sp, sp + 0.01, 0.005, lo=0.0, hi=0.3))
        say(f"softening {cal.softening_per_cycle:.4f}")

        def tau_err(logt: float) -> float:
            r = run(replace(cal, tau_tissue_s=math.exp(logt)), ("4.1", "4.5"))
            return math.log((_ratio(r, "4.5", "4.1", "kr") or 1e-9) / 0.70)
        lt = math.log(cal.tau_tissue_s)
        cal = replace(cal, tau_tissue_s=math.exp(_secant(tau_err, lt, lt + 0.2, 0.005, lo=math.log(0.05),
                                                         hi=math.log(5.0))))
        say(f"tau {cal.tau_tissue_s:.3f} s")
    lengths = list(cal.kwire_free_length_m)
    for table, pid in ((1, "1.1"), (2, "2.1"), (3, "3.3"), (4, "4.1")):
        target = PAPER_TABLE5[pid][1][2]

        def vtp_err(log_l: float, table: int = table, pid: str = pid, target: float = target) -> float:
            trial = list(lengths)
            trial[table - 1] = math.exp(log_l)
            r = run(replace(cal, kwire_free_length_m=tuple(trial)), (pid,))  # type: ignore[arg-type]
            return math.log((_median_vtp(r, pid) or 1e-9) / target)
        ll = math.log(lengths[table - 1])
        # VTP ∝ K_m ∝ L^-3 roughly: the first step is a Newton step on that law
        lengths[table - 1] = math.exp(_secant(vtp_err, ll, ll + vtp_err(ll) / 3.0, 0.01, lo=math.log(0.01),
                                              hi=math.log(0.1)))
        say(f"K-wire free length table {table}: {lengths[table - 1] * 1e3:.2f} mm")
    return replace(cal, kwire_free_length_m=tuple(lengths))  # type: ignore[arg-type]


def main() -> int:
    from sim_plant.experiments import CALIBRATION

    passes = int(sys.argv[1]) if len(sys.argv) > 1 else 2
    cal = fit(CALIBRATION, passes=passes, log=lambda line: print(line, file=sys.stderr, flush=True))
    print(repr(cal))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
