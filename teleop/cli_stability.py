"""``fracture-teleop stability``: the stability proof of the slave's interaction loop, on demand.

Runs :func:`teleop.slave.stability.check_stability` for a configuration
(``--config``) and the built-in admittance or a user's law
(``--controller FILE.py:NAME``) over the environments of the rig's
description (free motion, the tissue, bone contact up to twice the rig's
stiffest contact) and the latencies (0, nominal, maximum; or
``--latency-ms``), and prints per environment the gain and phase margins and
the closed-loop spectral radius (worst over the latencies), the law's
passivity, and the worst case. Exit 0 when proven, 3 (one line on stderr
naming the failing case) when not, 2 for bad input. ``--plot`` draws Bode
and Nyquist of the worst case's loop and a design chart of the proven
region over (M_d, D_d) with the configured point marked.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from teleop.core.errors import EXIT_UNSTABLE, UserError

if TYPE_CHECKING:
    from plant.description import RigDescription
    from teleop.slave.config import SlaveConfig
    from teleop.slave.control_law import LinearLaw
    from teleop.slave.stability import StabilityReport

HELP = ("prove the slave's interaction loop stable: gain/phase margins, spectral radius and passivity per "
        "environment (tissue, bone contact, latency), for the configuration or your own --controller")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", type=Path, metavar="FILE", help="slave configuration (TOML or JSON)")
    parser.add_argument("--rig-file", type=Path, metavar="RIG.toml",
                        help="the rig's own description: drive dynamics and the stiffest contact the proof covers "
                             "(plant/description.py; default: the reference rig of the paper)")
    parser.add_argument("--controller", metavar="FILE.py:NAME",
                        help="your own control law: NAME(period_s) returns a discrete SISO control.StateSpace, "
                             "force error F_cmd - F_load (N) -> velocity setpoint (m/s)")
    parser.add_argument("--latency-ms", metavar="L[,L…]",
                        help="prove at these sensor latencies (ms, each below one sensor period) instead of "
                             "0, nominal and maximum")
    parser.add_argument("--json", action="store_true", help="print the report as one JSON object")
    parser.add_argument("--plot", type=Path, metavar="OUT.png",
                        help="Bode and Nyquist of the worst case, design chart over (M_d, D_d)")
    parser.add_argument("--chart-grid", type=int, default=9, metavar="N",
                        help="design chart resolution: N x N configurations (default 9; about 0.2 s each)")


def _latencies(text: str | None, sensor_period_s: float) -> list[float] | None:
    if text is None:
        return None
    out = []
    for part in text.split(","):
        try:
            v = float(part.strip())
        except ValueError:
            raise UserError(f"--latency-ms {part.strip()!r}: expected a number of milliseconds") from None
        if not (math.isfinite(v) and 0.0 <= v < sensor_period_s * 1e3):
            raise UserError(f"--latency-ms {part.strip()}: must be 0 … below one sensor period "
                            f"({sensor_period_s * 1e3:g} ms)")
        out.append(v * 1e-3)
    return out


def run(args: argparse.Namespace) -> int:
    import warnings

    from teleop.slave.config import SlaveConfig, load_config
    from plant.description import REFERENCE_RIG, load_rig_file
    from teleop.slave.stability import describe_case, prove

    if not 2 <= args.chart_grid <= 40:
        raise UserError(f"--chart-grid {args.chart_grid}: must be 2 … 40")
    config = load_config(args.config) if args.config else SlaveConfig()
    rig = load_rig_file(args.rig_file) if args.rig_file else REFERENCE_RIG
    latencies = _latencies(args.latency_ms, config.sensor_period_s)
    law = None
    if args.controller:
        from teleop.slave.control_law import load_controller

        law = load_controller(args.controller, config.control_period_s)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        # always computed afresh for the command (no file cache); memoised in this process only
        report = prove(config, rig, law=law, latencies_s=latencies, file_cache=False)
    if args.plot is not None:
        _plot(args.plot, config, law, report, args.chart_grid, rig)
    if args.json:
        json.dump(report.to_json_dict(), sys.stdout, indent=1)
        sys.stdout.write("\n")
    else:
        _print(config, law, report)
    sys.stdout.flush()
    if not report.ok:
        what = f"control law {law.name}" if law is not None else "configuration"
        print(f"fracture-teleop stability: NOT PROVEN: {what}: {report.reason}", file=sys.stderr)
        return EXIT_UNSTABLE
    if not args.json:
        print(f"proven stable; worst case {describe_case(report.worst_case)}")
    return 0


def _fmt(x: float, spec: str) -> str:
    return format("∞", ">" + spec.split(".")[0]) if math.isinf(x) else format(x, spec)


def _print(config: SlaveConfig, law: LinearLaw | None, report: StabilityReport) -> None:
    from teleop.slave.stability import MIN_GAIN_MARGIN_DB, MIN_PHASE_MARGIN_DEG

    adm = config.admittance
    if law is None:
        print(f"law: built-in admittance M_d = {adm.mass_kg:g} kg, D_d = {adm.damping_n_s_per_m:g} N·s/m, "
              f"K_d = {adm.stiffness_n_per_m:g} N/m at {config.control_rate_hz:g} Hz")
    else:
        print(f"law: {law.name}: {law.n_states} state(s), D = {law.d:.6g}, anti-windup conditioning "
              f"{law.conditioning}, steady damping {law.equivalent_damping_n_s_per_m():.6g} N·s/m")
    lat = ", ".join(f"{x * 1e3:g}" for x in report.meta.get("latencies_s", []))
    print(f"environments: free, tissue, bone contact up to {report.stiffness_margin:g} × the rig's stiffest contact "
          f"{report.k_max_n_per_m:.0f} N/m; sensor latencies {lat} ms; control {config.control_rate_hz:g} Hz, "
          f"sensor {config.sensor_rate_hz:g} Hz")
    print(f"{'environment':<28} {'k N/m':>8} {'GM dB':>7} {'PM °':>7} {'radius':>7} {'at ms':>5}  ok")
    by_env: dict[str, list[Any]] = {}
    for c in report.cases:
        by_env.setdefault(c.environment, []).append(c)
    for name, cases in by_env.items():
        gm = min(cases, key=lambda c: c.gain_margin_db)
        pm = min(cases, key=lambda c: c.phase_margin_deg)
        rho = max(cases, key=lambda c: c.spectral_radius)
        worst = min(cases, key=lambda c: (c.ok, min(c.gain_margin_db / MIN_GAIN_MARGIN_DB,
                                                    c.phase_margin_deg / MIN_PHASE_MARGIN_DEG)))
        print(f"{name:<28} {cases[0].stiffness_n_per_m:>8.0f} {_fmt(gm.gain_margin_db, '7.1f')} "
              f"{_fmt(pm.phase_margin_deg, '7.1f')} {rho.spectral_radius:>7.4f} {worst.latency_s * 1e3:>5g}  "
              f"{'yes' if all(c.ok for c in cases) else 'NO'}")
    passive = report.passivity_min_re >= 0.0
    print(f"passivity: min Re Y(e^jωT) = {report.passivity_min_re:.3g} m/(N·s) over (0, π/T]: "
          f"{'passive' if passive else 'NOT passive'}")
    print(f"required: gain margin ≥ {MIN_GAIN_MARGIN_DB:g} dB, phase margin ≥ {MIN_PHASE_MARGIN_DEG:g}°, "
          "closed-loop spectral radius < 1 (one simple eigenvalue at z = 1, a conserved offset, set aside: free "
          "motion's position; with K_d > 0 the spring's reference), passive")


def _plot(path: Path, config: SlaveConfig, law: LinearLaw | None, report: StabilityReport, grid: int,
          rig: RigDescription) -> None:
    import warnings

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from teleop.slave.stability import environments, frequency_response, lifted_loop
    from teleop.studies.stability import design_chart

    worst = report.worst_case
    env = next(e for e in environments(report.k_max_n_per_m, report.stiffness_margin, bound=rig.environment)
               if e.name == worst.environment)
    L = lifted_loop(config, rig.drive, env, worst.latency_s, law)
    w_nyq = math.pi / L.dt
    omega = np.geomspace(w_nyq * 1e-4, w_nyq * (1 - 1e-6), 800)
    resp = frequency_response(L, omega)
    fig, axes = plt.subplots(2, 2, figsize=(12, 9))
    hz = omega / (2 * math.pi)
    axes[0, 0].semilogx(hz, 20 * np.log10(np.abs(resp) + 1e-300))
    axes[0, 0].axhline(0.0, color="k", lw=0.6)
    axes[0, 0].set_ylabel("|L| (dB)")
    axes[0, 0].set_title(f"worst case: {worst.environment}, latency {worst.latency_s * 1e3:g} ms — "
                         f"GM {worst.gain_margin_db:.1f} dB, PM {worst.phase_margin_deg:.1f}°", fontsize=9)
    axes[1, 0].semilogx(hz, np.degrees(np.unwrap(np.angle(resp))))
    axes[1, 0].axhline(-180.0, color="r", lw=0.6, ls="--")
    axes[1, 0].set_ylabel("phase L (°)")
    axes[1, 0].set_xlabel(f"frequency (Hz), loop sampled at the sensor rate {config.sensor_rate_hz:g} Hz")
    ax = axes[0, 1]
    ax.plot(resp.real, resp.imag, label="L(e^{jωT}), ω > 0")
    ax.plot(resp.real, -resp.imag, ls="--", alpha=0.5, label="ω < 0")
    ax.plot([-1.0], [0.0], "r+", ms=12, label="−1")
    theta = np.linspace(0, 2 * math.pi, 200)
    ax.plot(np.cos(theta), np.sin(theta), color="0.7", lw=0.6)
    g = 10 ** (-6.0 / 20.0)
    ax.plot(-g, 0.0, "kx", label="−1/(6 dB)")
    lim = 2.0
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_aspect("equal")
    ax.set_title("Nyquist (zoomed on the critical point)", fontsize=9)
    ax.legend(fontsize=7, loc="lower right")
    masses = np.geomspace(0.3, 30.0, grid)
    dampings = np.geomspace(300.0, 10000.0, grid)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        score = design_chart(config, masses, dampings, rig, k_max_n_per_m=report.k_max_n_per_m)
    ax = axes[1, 1]
    mesh = ax.pcolormesh(masses, dampings, np.minimum(score, 3.0), shading="nearest", cmap="RdYlGn", vmin=0, vmax=2)
    if np.nanmax(score) >= 1.0 > np.nanmin(score):
        ax.contour(masses, dampings, score, levels=[1.0], colors="k", linewidths=1.2)
    ax.set_xscale("log")
    ax.set_yscale("log")
    adm = config.admittance
    ax.plot([adm.mass_kg], [adm.damping_n_s_per_m], "k*", ms=14, label="configured (built-in)")
    if law is not None:
        d_eq = law.equivalent_damping_n_s_per_m()
        if math.isfinite(d_eq):
            ax.axhline(d_eq, color="b", ls=":", label=f"{law.name}: steady damping")
    ax.set_xlabel("M_d (kg)")
    ax.set_ylabel("D_d (N·s/m)")
    ax.set_title("built-in admittance: proof score min(GM/6 dB, PM/45°); black line = proven boundary", fontsize=9)
    ax.legend(fontsize=7, loc="lower right")
    fig.colorbar(mesh, ax=ax, label="score (≥ 1 proven)")
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=100)
    except OSError as exc:
        raise UserError(f"--plot {path}: cannot write: {exc.strerror or exc}") from None
    finally:
        plt.close(fig)
