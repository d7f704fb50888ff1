"""Report the comparison: a text table, a JSON object, a markdown report with plots.

One table row per detector and condition group (plus an ``all`` row per
detector), at the threshold chosen on the calibration split. The markdown
report (``report.md`` in the output folder) adds the paper's published
threshold, the hindsight bound, the closed-loop results when available and
three figures: delay against false alarms over a threshold sweep, delay by
noise level, and per-scenario results.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np

from detection.evaluation.runner import ALL, DetectorResult, EvaluationResult
from detection.metrics import DelayStats, Summary, SweepResult
from teleop.core.jsonable import finite_or_none


def _num(x: float | None, fmt: str = "{:.0f}") -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    if isinstance(x, float) and math.isinf(x):
        return "inf"
    return fmt.format(x)


def _rate(s: Summary) -> str:
    if s.n_contacts == 0:
        return "-"
    return f"{s.n_detected}/{s.n_contacts}"


def _thr(x: float | tuple[float, ...]) -> str:
    if isinstance(x, tuple):
        return _thr(x[0]) if len(x) == 1 else "per sensor"
    return f"{x:.3g}"


def rows(result: EvaluationResult) -> list[dict[str, Any]]:
    """Table rows: one per detector and group, then the detector's ``all`` row."""
    out = []
    for d in result.detectors:
        for g in (*result.groups, ALL):
            s = d.test if g == ALL else d.by_group.get(g)
            if s is None:
                continue
            thr = list(d.group_thresholds.get(g, ())) if g != ALL else sorted({c.threshold for c in d.cases})
            out.append({"detector": d.key, "label": d.label, "group": g, "thresholds": thr, **summary_dict(s)})
    return out


def summary_dict(s: Summary) -> dict[str, Any]:
    def clean(x: float) -> float | None:
        return None if isinstance(x, float) and (math.isnan(x) or math.isinf(x)) else x

    d = s.delay
    return {
        "n_cases": s.n_cases,
        "n_contacts": s.n_contacts,
        "n_detected": s.n_detected,
        "n_clean_detected": s.n_clean_detected,
        "detection_rate": clean(s.detection_rate),
        "clean_detection_rate": clean(s.clean_detection_rate),
        "false_alarms": s.false_alarms,
        "non_collision_h": s.non_collision_h,
        "false_alarms_per_h": clean(s.false_alarms_per_h),
        "delay_samples": {"median": clean(d.median_samples), "p95": clean(d.p95_samples), "max": clean(d.max_samples)},
        "delay_ms": {"median": clean(d.median_ms), "p95": clean(d.p95_ms), "max": clean(d.max_ms)},
    }


HEADER = (
    f"{'detector':<14} {'group':<22} {'threshold':>10} {'detected':>9} {'clean':>6} {'FA':>4} {'FA/h':>7}"
    f" {'delay ms p50/p95/max':>21} {'samples p50/p95/max':>20}"
)


def _line(key: str, group: str, thr: float | tuple[float, ...], s: Summary) -> str:
    d = s.delay
    ms = f"{_num(d.median_ms)}/{_num(d.p95_ms)}/{_num(d.max_ms)}"
    sm = f"{_num(d.median_samples)}/{_num(d.p95_samples)}/{_num(d.max_samples)}"
    clean = "-" if s.n_contacts == 0 else f"{s.n_clean_detected}"
    return (
        f"{key:<14} {group[:22]:<22} {_thr(thr):>10} {_rate(s):>9} {clean:>6} {s.false_alarms:>4}"
        f" {_num(s.false_alarms_per_h, '{:.1f}'):>7} {ms:>21} {sm:>20}"
    )


def closed_loop_text(closed: dict[str, Any] | None) -> list[str]:
    """Closed-loop summary lines for the terminal."""
    if not closed:
        return []
    if not closed.get("available"):
        return [f"closed loop: not available ({closed.get('reason')})"]
    out = ["closed loop (lockstep sessions, scripted operators): slave detector, group -> detected/contacts, false, "
           "peak contact force N, travel after contact mm, approach s"]
    for d, groups in closed["summary"].items():
        for g, s in groups.items():
            pf, tr, ap = s["peak_contact_force_n"], s["travel_after_contact_mm"], s["approach_time_s"]
            meets = {True: "targets met", False: "TARGETS MISSED", None: ""}[s["meets_targets"]]
            out.append(
                f"  {d:<10} {g[:22]:<22} detected {s['detected']}/{s['contacts']}, false {s['false_detections']}, "
                f"peak median {_num(pf['median'], '{:.2f}')} max {_num(pf['max'], '{:.2f}')}, travel median "
                f"{_num(tr['median'], '{:.3f}')} max {_num(tr['max'], '{:.3f}')}, approach median "
                f"{_num(ap['median'], '{:.2f}')} {meets}"
            )
    for d, r in (closed.get("approach_ratio") or {}).items():
        out.append(f"  {d:<10} steady approach 9 mm/s, 20 mm: time / without detector max {_num(r['max_ratio'], '{:.3f}')}")
    return out


def text_table(result: EvaluationResult) -> str:
    """The comparison table for a terminal."""
    lines = [
        f"suite {result.suite}: {result.n_calibration} calibration + {result.n_test} test cases, "
        f"{result.test_non_collision_h * 60:.1f} min of non-collision operation scored; thresholds "
        f"from calibration per sensor (target <= {result.config.fa_target_per_h:g} false alarms/h), "
        f"max delay {result.config.policy.max_delay_s:g} s",
        HEADER,
    ]
    for d in result.detectors:
        for g in result.groups:
            if g in d.by_group:
                lines.append(_line(d.key, g, d.group_thresholds[g], d.by_group[g]))
        lines.append(_line(d.key, ALL, tuple(sorted({c.threshold for c in d.cases})), d.test))
        if d.published_test is not None and d.published_threshold is not None:
            lines.append(_line(d.key, "all @ paper thr", d.published_threshold, d.published_test))
    if result.hindsight is not None:
        h = result.hindsight.overall
        ms = f"{_num(h.median_ms)}/{_num(h.p95_ms)}/{_num(h.max_ms)}"
        sm = f"{_num(h.median_samples)}/{_num(h.p95_samples)}/{_num(h.max_samples)}"
        lines.append(
            f"{'hindsight':<14} {ALL:<22} {'-':>10} {'offline':>9} {'-':>6} {'-':>4} {'-':>7}"
            f" {ms:>21} {sm:>20}  (|location error|, not a detector)"
        )
    lines += closed_loop_text(result.closed_loop)
    return "\n".join(lines)


def _delay_dict(d: DelayStats) -> dict[str, Any]:
    return summary_dict(Summary(0, 0, 0, 0, math.nan, math.nan, 0, 0.0, math.nan, d))["delay_ms"] | {
        "samples": {"median": d.median_samples, "p95": d.p95_samples, "max": d.max_samples},
        "n": d.n,
    }


def _sweep_dict(s: SweepResult) -> dict[str, Any]:
    def lst(a: np.ndarray) -> list[float | None]:
        return [finite_or_none(x) for x in a]

    return {
        "thresholds": lst(s.thresholds),
        "detection_rate": lst(s.detection_rate),
        "false_alarms_per_h": lst(s.false_alarms_per_h),
        "median_delay_ms": lst(s.median_delay_ms),
        "p95_delay_ms": lst(s.p95_delay_ms),
    }


def to_json(result: EvaluationResult) -> dict[str, Any]:
    """The whole result as plain JSON values."""
    dets = []
    for d in result.detectors:
        dets.append(
            {
                "key": d.key,
                "label": d.label,
                "description": d.description,
                "score_unit": d.score_unit,
                "calibration": {
                    sensor: {
                        "threshold": ch.threshold,
                        "met_fa_target": ch.met_target,
                        "summary": summary_dict(ch.calibration),
                    }
                    for sensor, ch in d.choices.items()
                },
                "test": summary_dict(d.test),
                "by_group": {g: summary_dict(s) for g, s in d.by_group.items()},
                "published_threshold": d.published_threshold,
                "published_test": None if d.published_test is None else summary_dict(d.published_test),
                "published_by_group": {g: summary_dict(s) for g, s in d.published_by_group.items()},
                "cases": [
                    {
                        "case": c.case,
                        "group": c.group,
                        "sensor": c.sensor,
                        "threshold": c.threshold,
                        "has_contact": c.has_contact,
                        "detected": c.detected,
                        "delay_samples": c.delay_samples,
                        "delay_ms": c.delay_ms,
                        "false_alarms": c.false_alarms,
                        "peak_score": finite_or_none(c.peak_score),
                    }
                    for c in d.cases
                ],
                "sweep": _sweep_dict(d.sweep),
                "sweep_sensor": d.sweep_sensor,
                "compute_s": d.compute_s,
            }
        )
    hind = None
    if result.hindsight is not None:
        h = result.hindsight
        hind = {
            "label": h.label,
            "abs_error": _delay_dict(h.overall),
            "by_group": {g: _delay_dict(s) for g, s in h.by_group.items()},
            "cases": [{"case": c, "group": g, "error_samples": es, "error_ms": em} for c, g, es, em in h.errors],
        }
    return {
        "suite": result.suite,
        "config": {
            "refractory_s": result.config.policy.refractory_s,
            "max_delay_s": result.config.policy.max_delay_s,
            "fa_target_per_h": result.config.fa_target_per_h,
        },
        "n_calibration": result.n_calibration,
        "n_test": result.n_test,
        "calibration_non_collision_h": result.calibration_non_collision_h,
        "test_non_collision_h": result.test_non_collision_h,
        "groups": list(result.groups),
        "rows": rows(result),
        "detectors": dets,
        "hindsight": hind,
        "closed_loop": result.closed_loop,
        "elapsed_s": result.elapsed_s,
    }


# --------------------------------------------------------------------------- plots


def _plot_sweeps(result: EvaluationResult, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4.8))
    for d in result.detectors:
        s = d.sweep
        fa = np.nan_to_num(s.false_alarms_per_h, nan=0.0)
        (line,) = ax1.plot(fa, s.median_delay_ms, ".-", label=d.label, alpha=0.8)
        ax2.plot(fa, s.detection_rate, ".-", color=line.get_color(), alpha=0.8)
        k = int(np.argmin(np.abs(s.thresholds - d.choices[d.sweep_sensor].threshold)))
        ax1.plot(fa[k], s.median_delay_ms[k], "o", ms=9, mfc="none", color=line.get_color())
        ax2.plot(fa[k], s.detection_rate[k], "o", ms=9, mfc="none", color=line.get_color())
    for ax in (ax1, ax2):
        ax.set_xscale("symlog", linthresh=1.0)
        ax.set_xlabel(f"false alarms per hour of non-collision operation (test split, {result.detectors[0].sweep_sensor})")
        ax.grid(True, alpha=0.3)
    ax1.set_ylabel("median detection delay (ms, detected contacts)")
    ax1.set_yscale("log")
    ax2.set_ylabel("detection rate")
    ax2.set_ylim(-0.02, 1.02)
    ax1.set_title("delay vs false alarms over a threshold sweep")
    ax2.set_title("detection rate vs false alarms (circles: calibrated)")
    ax1.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


_NOISE = re.compile(r"noise ([0-9.]+) N")


def noise_groups(result: EvaluationResult) -> list[tuple[float, str]]:
    out = []
    for g in result.groups:
        m = _NOISE.fullmatch(g)
        if m:
            out.append((float(m.group(1)), g))
    return sorted(out)


def _plot_noise(result: EvaluationResult, path: Path) -> bool:
    levels = noise_groups(result)
    if not levels:
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4.5))
    x = [lv for lv, _ in levels]
    for d in result.detectors:
        med = [d.by_group[g].delay.median_ms if g in d.by_group else math.nan for _, g in levels]
        det = [d.by_group[g].detection_rate if g in d.by_group else math.nan for _, g in levels]
        (line,) = ax1.plot(x, med, "o-", label=d.label)
        ax2.plot(x, det, "o-", color=line.get_color())
    for ax in (ax1, ax2):
        ax.set_xscale("log")
        ax.set_xlabel("sensor noise sigma (N)")
        ax.grid(True, alpha=0.3)
    ax1.set_ylabel("median delay (ms)")
    ax2.set_ylabel("detection rate")
    ax2.set_ylim(-0.02, 1.02)
    ax1.set_title("delay by noise level (calibrated thresholds)")
    ax2.set_title("detection rate by noise level")
    ax1.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def _plot_cases(result: EvaluationResult, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [c.case for c in result.detectors[0].cases]
    nd = len(result.detectors)
    delay = np.full((len(names), nd), np.nan)
    fa = np.zeros((len(names), nd), dtype=int)
    contact = np.array([c.has_contact for c in result.detectors[0].cases])
    for j, d in enumerate(result.detectors):
        for i, c in enumerate(d.cases):
            if c.delay_ms is not None:
                delay[i, j] = c.delay_ms
            fa[i, j] = c.false_alarms
    fig, ax = plt.subplots(figsize=(2.0 + 1.1 * nd, 1.5 + 0.2 * len(names)))
    masked = np.ma.masked_invalid(delay)
    im = ax.imshow(np.log10(np.clip(masked, 1.0, None)), aspect="auto", cmap="viridis_r")
    for i in range(len(names)):
        for j in range(nd):
            txt = ""
            if contact[i] and np.isnan(delay[i, j]):
                txt = "MISS"
            elif contact[i]:
                txt = f"{delay[i, j]:.0f}"
            if fa[i, j]:
                txt += f" +{fa[i, j]}FA"
            ax.text(j, i, txt, ha="center", va="center", fontsize=6, color="red" if "MISS" in txt or "FA" in txt else "black")
    ax.set_xticks(range(nd), [d.key for d in result.detectors], rotation=30, ha="right", fontsize=7)
    ax.set_yticks(range(len(names)), names, fontsize=6)
    cb = fig.colorbar(im, ax=ax)
    cb.set_label("log10 delay (ms)")
    ax.set_title("per-scenario (test split): delay ms, MISS, +n false alarms")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# --------------------------------------------------------------------------- markdown


def _md_table(result: EvaluationResult, published: bool = False) -> list[str]:
    out = [
        "| detector | group | threshold | detected | clean | false alarms | FA/h | delay ms p50 / p95 / max | samples p50 / p95 / max |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for d in result.detectors:
        if published and d.published_test is None:
            continue
        groups = d.published_by_group if published else d.by_group
        total = d.published_test if published else d.test
        assert total is not None
        for g in (*result.groups, ALL):
            s = total if g == ALL else groups.get(g)
            if s is None:
                continue
            if published:
                thr: float | tuple[float, ...] = float(d.published_threshold or 0.0)
            elif g == ALL:
                thr = tuple(sorted({c.threshold for c in d.cases}))
            else:
                thr = d.group_thresholds[g]
            dl = s.delay
            clean = "-" if s.n_contacts == 0 else str(s.n_clean_detected)
            out.append(
                f"| {d.label} | {'**all**' if g == ALL else g} | {_thr(thr)} | {_rate(s)} | {clean} | {s.false_alarms} | "
                f"{_num(s.false_alarms_per_h, '{:.1f}')} | {_num(dl.median_ms)} / {_num(dl.p95_ms)} / {_num(dl.max_ms)} | "
                f"{_num(dl.median_samples)} / {_num(dl.p95_samples)} / {_num(dl.max_samples)} |"
            )
    return out


def _md_thresholds(result: EvaluationResult) -> list[str]:
    sensors = list(dict.fromkeys(s for d in result.detectors for s in d.choices))
    out = ["| detector | " + " | ".join(sensors) + " |", "|---|" + "---:|" * len(sensors)]
    for d in result.detectors:
        cells = []
        for s in sensors:
            ch = d.choices.get(s)
            cells.append("-" if ch is None else _thr(ch.threshold) + ("" if ch.met_target else " (target missed)"))
        out.append(f"| {d.label} | " + " | ".join(cells) + " |")
    return out


def write_markdown(result: EvaluationResult, out_dir: Path, plots: bool = True) -> Path:
    """Write ``report.md`` (and its figures, and ``results.json``) into ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    cfg = result.config
    lines = [
        f"# Detection evaluation — suite `{result.suite}`",
        "",
        f"{result.n_calibration} calibration and {result.n_test} test recordings from the simulated rig; "
        f"{result.calibration_non_collision_h * 60:.1f} min (calibration) and "
        f"{result.test_non_collision_h * 60:.1f} min (test) of non-collision operation.",
        "",
        "Rules: an alarm is a rising edge of score >= threshold (refractory "
        f"{cfg.policy.refractory_s:g} s); an alarm before the true contact is a false alarm; the first alarm "
        f"within {cfg.policy.max_delay_s:g} s after contact is the detection. Each detector's threshold is chosen on "
        f"the calibration split, per sensor configuration (false alarms <= {cfg.fa_target_per_h:g}/h, then highest "
        "detection rate, then shortest delay), and applied unchanged to the test split, which is what every number "
        "below describes. "
        "*clean* = detected with no earlier false alarm in the same recording.",
        "",
        "## Comparison at the calibrated thresholds",
        "",
        *_md_table(result),
        "",
        "## Calibrated thresholds (per sensor configuration)",
        "",
        *_md_thresholds(result),
        "",
    ]
    if any(d.published_test is not None for d in result.detectors):
        lines += ["## The paper's method at its published threshold (10), uncalibrated", "", *_md_table(result, True), ""]
    if result.hindsight is not None:
        h = result.hindsight
        lines += [
            "## Offline hindsight bound",
            "",
            f"{h.label}: told that one kink lies within 0.3 s of the contact, it locates it with "
            f"|error| median {_num(h.overall.median_ms)} ms, p95 {_num(h.overall.p95_ms)} ms, max "
            f"{_num(h.overall.max_ms)} ms ({_num(h.overall.median_samples)} / {_num(h.overall.p95_samples)} / "
            f"{_num(h.overall.max_samples)} samples) over {h.overall.n} contacts.",
            "",
            "| group | n | abs error ms p50 / p95 / max |",
            "|---|---:|---:|",
        ]
        for g, s in h.by_group.items():
            lines.append(f"| {g} | {s.n} | {_num(s.median_ms)} / {_num(s.p95_ms)} / {_num(s.max_ms)} |")
        lines.append("")
    lines += ["## Closed loop: peak contact force and travel after contact", ""]
    if result.closed_loop and result.closed_loop.get("available"):
        lines += [str(result.closed_loop.get("markdown", ""))]
    else:
        reason = (result.closed_loop or {}).get("reason", "the closed-loop lockstep session is not available")
        lines += [f"Not yet available: {reason}."]
    lines.append("")
    if plots:
        _plot_sweeps(result, out_dir / "delay_vs_false_alarms.png")
        lines += ["## Figures", "", "![delay vs false alarms](delay_vs_false_alarms.png)", ""]
        if _plot_noise(result, out_dir / "delay_by_noise.png"):
            lines += ["![delay by noise level](delay_by_noise.png)", ""]
        _plot_cases(result, out_dir / "per_scenario.png")
        lines += ["![per-scenario results](per_scenario.png)", ""]
    lines += ["## Detectors", ""]
    for d in result.detectors:
        lines.append(f"- **{d.label}** (`{d.key}`, score in {d.score_unit}): {d.description}.")
    lines += ["", "## Per-case results (test split)", "", "| case | " + " | ".join(d.key for d in result.detectors) + " |"]
    lines.append("|---|" + "---:|" * len(result.detectors))
    for i, c0 in enumerate(result.detectors[0].cases):
        cells = []
        for d in result.detectors:
            c = d.cases[i]
            cell = ("miss" if not c.detected else f"{c.delay_ms:.0f} ms") if c.has_contact else "-"
            if c.false_alarms:
                cell += f" +{c.false_alarms} FA"
            cells.append(cell)
        lines.append(f"| {c0.case} | " + " | ".join(cells) + " |")
    lines.append("")
    path = out_dir / "report.md"
    path.write_text("\n".join(lines), encoding="utf-8")
    (out_dir / "results.json").write_text(json.dumps(to_json(result), indent=1), encoding="utf-8")
    return path
