"""The rig's servo-tick loop compiled with numba: the fast path of :mod:`sim_plant.rig`.

:func:`sim_plant.rig.rig_step` is the reference: readable, pure, one frozen
:class:`~sim_plant.rig_model.RigState` in and out. Stepping it costs about 20 µs of
per-call bookkeeping (unpacking and rebuilding 45 state fields, enum and
parameter look-ups) plus 4–12 µs per 0.5 ms servo tick in CPython. This module
keeps the same arithmetic, operation for operation, in one loop compiled by
numba (``cache=True``, so a process loads it from ``__pycache__`` instead of
compiling) over the state held in two small numpy arrays, and
:class:`RigEngine` keeps that state between calls (nothing is rebuilt per
call). ``tests/sim_plant/test_rig_kernel.py`` checks fast == reference to
1e-12 over whole traces (telemetry, state, ground truth; ideal, realistic and
all-disturbances rigs, several experiments, closed loop).

numba is optional (the ``fast`` extra, which the ``test`` extra includes):
without it, or with ``FRACTURE_TELEOP_JIT=0`` in the environment,
:func:`available` is False and :class:`sim_plant.rig.SimRig` steps the
reference. A seed beyond 63 bits also takes the reference path. Loading the
kernel costs a process 0.6–1.5 s, so by default (``auto``) a rig starts on
the reference and switches once the process has stepped
:data:`AUTO_AFTER_TICKS`; the batch commands (``simulate``, ``experiments``,
``evaluate``, ``campaign``) call :func:`prefer_compiled` to use it from the
start (``FRACTURE_TELEOP_JIT=1`` does that everywhere).

Layout: the state is ``F`` (floats) and ``I`` (integers) indexed by the
``F_*`` / ``I_*`` constants; the run's constants are ``P`` (floats) and ``Q``
(integers); ``G`` holds per-strip-group arrays, ``FL`` the flicker poles,
``W`` the gauge weights, ``B`` the counter-based random streams' keys. The
kernel takes the call's command as scalars (the drive's acceptance runs
compiled too: a call crosses into machine code once and Python writes no array
element), writes the drive reports and the sensor samples of a call into
``OF`` / ``OI`` and returns their counts; the wrapper turns them into
:class:`plant.interface.AxisState` / :class:`plant.interface.ForceSample`
and delivers them after the sensor latency, in time order, as the reference
does. :meth:`RigEngine.advance_samples` delivers only the samples, each with
the drive's latest report before it, without building the reports (the
evaluation's case generation); :meth:`RigEngine.readout` reads the fields a
commander needs without building the whole state (``experiments.simulate``).
:func:`_run_periods` (:meth:`RigEngine.run_periods`) runs many command periods
in one call, the latency queue and the attaching of the drive's report done
compiled too, with the stop rules its callers need (a move arrived, a time, a
while after contact): the case generation and the paper protocol cross into
machine code once a phase instead of once every 10 ms.
"""

from __future__ import annotations

import contextlib
import math
import os
from collections import deque
from collections.abc import Iterator
from typing import Any, Callable

import numpy as np

from plant.interface import AxisMode, AxisState, DriveFault, ForceSample, SensorFlag
from sim_plant.axis import check_command as _check_command

# --- state: floats
(F_X, F_V, F_ACC, F_DC, F_FT, F_FC, F_TCONTACT, F_TONSET, F_SETPOINT, F_VLIM, F_FLIM, F_LASTCMD, F_XREF, F_VREF,
 F_INTEG, F_XMEAS, F_VEST, F_FM, F_DRIFT, F_BIAS, F_FFILT, F_CPOS, F_BOFF, F_WPOS, F_FTA, F_STICKMU, F_FRY, F_FRV,
 F_CABLE0, F_TZERO, N_F) = range(31)
# --- state: integers
(I_TICK, I_MODE, I_FAULTS, I_HOLDING, I_KSAMPLE, I_SEQ, I_GAP, I_KREPORT, I_STICKEV, I_SLOWRAW, N_I) = range(11)
# --- constants: floats
(P_PERIOD, P_HSUB, P_KP, P_KD, P_KI, P_ALPHA, P_MASS, P_MPAY, P_RES, P_BVISC, P_TIMEOUT, P_KE, P_KKC, P_ETAC, P_XC,
 P_CCF0, P_CCF1, P_CCF2, P_CCS0, P_CCS1, P_CCS2, P_DECF, P_DECS, P_SRATE, P_STRATE, P_LPGAIN, P_FELIM, P_MOTORLIM,
 P_ACCLIM, P_DECLIM, P_TRAVMIN, P_TRAVMAX, P_STATIC, P_COUL, P_BRAKE, P_TAUSLOW, P_SDECF, P_SDECS,
 P_DRIFTRATE, P_DRIFTWALK, P_DROPP, P_NOISESTD, P_SRES, P_SRANGE,
 P_LSLEAD, P_LSPE, P_LSSE, P_LSSPR, P_LSBACK, P_PH0, P_PH1,
 P_SSWRAP, P_SSMUS, P_SSMUK, P_SSCV, P_SSRATIO,
 P_WHITESTD, P_COUNTN,
 P_TDCOEFF, P_TDWARM, P_TDTAU, P_TDT0, P_TDAMB,
 P_FW, P_FZ, P_FMASS, P_FCABLE, P_FA00, P_FA01, P_FA10, P_FA11, P_FB0, P_FB1, N_P) = range(74)
# --- constants: integers
(Q_NSUB, Q_KIN, Q_NGROUPS, Q_LP, Q_ANY, Q_LS, Q_SS, Q_NOISE, Q_THERMAL, Q_VIB, Q_SLOW, Q_NPOLES, Q_NSTRIPS,
 Q_NAXISCAP, Q_NSAMPLECAP, N_Q) = range(16)
# --- G rows (per group unless noted)
G_S, G_SL, G_KS, G_OFF, G_F0, G_F1, G_F2, G_S0, G_S1, G_S2, G_KSLOW, N_G = range(12)
# --- random streams (sim_plant.sensor and sim_plant.disturbances)
B_NOISE, B_DRIFT, B_DROP, B_FLICKER, B_STICK, B_WHITE, N_B = range(7)
_STREAMS = (1, 2, 3, 11, 12, 14)

_EPS_T = 1e-9
_DISABLED, _VELOCITY = int(AxisMode.DISABLED), int(AxisMode.VELOCITY)
_F_TIMEOUT, _F_FORCE, _F_LIMIT, _F_FOLLOW = (int(DriveFault.COMMAND_TIMEOUT), int(DriveFault.FORCE_LIMIT),
                                             int(DriveFault.POSITION_LIMIT), int(DriveFault.FOLLOWING_ERROR))
_SATURATED, _GAP_BEFORE = int(SensorFlag.SATURATED), int(SensorFlag.GAP_BEFORE)
_F_REFUSED = int(DriveFault.COMMAND_REFUSED)
_F_NOT_REFUSED_TIMEOUT = ~(_F_REFUSED | _F_TIMEOUT)
_MODE_DISABLED = AxisMode.DISABLED  # a module constant: enum member reads cost on Python 3.11 (issue 14)

_C1 = np.uint64(0x9E3779B97F4A7C15)
_C2 = np.uint64(0xBF58476D1CE4E5B9)
_C3 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
_TWO_PI = 2.0 * math.pi


def _uniform(key: Any, k: int) -> float:
    # sim_plant.sensor.uniform with the first two splitmix rounds (seed, stream) precomputed in ``key``
    z = key ^ np.uint64(k)
    z = z + _C1
    z = (z ^ (z >> _S30)) * _C2
    z = (z ^ (z >> _S27)) * _C3
    z = z ^ (z >> _S31)
    return (float(z >> _S11) + 0.5) * (1.0 / 9007199254740992.0)


def _normal(key: Any, k: int) -> float:
    u1 = _uniform(key, 2 * k)
    u2 = _uniform(key, 2 * k + 1)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


def _round(x: float) -> float:
    return np.rint(x)  # Python's round(): half to even


def _ramp(v: float, target: float, dv: float) -> float:
    if v < target:
        return min(v + dv, target)
    return max(v - dv, target)


def _step_coefficients(ks: float, kk: float, eta: float, h: float) -> tuple[float, float, float]:
    a = (ks + kk) / eta
    b = ks / eta
    one_minus_phi = -math.expm1(-a * h)
    phi = 1.0 - one_minus_phi
    c0 = b * one_minus_phi / a
    ah = a * h
    if ah < 1e-3:
        ramp = h * (0.5 - ah / 6.0 + ah * ah / 24.0)
    else:
        ramp = (h / a - one_minus_phi / (a * a)) / h
    c1 = b * ramp
    return phi, c0, c1


def _transmission_error(P: Any, nut: float) -> float:
    rev = 2.0 * math.pi * nut / P[P_LSLEAD]
    return P[P_LSPE] * math.sin(rev + P[P_PH0]) + P[P_LSSE] * math.sin(rev * P[P_LSSPR] / 4.0 + P[P_PH1])


def _backlash_offset(P: Any, offset: float, nut_step: float, load: float, friction: float, k_contact: float,
                     k_tissue: float) -> float:
    half = 0.5 * P[P_LSBACK]
    o = offset - nut_step
    if abs(load) > friction:
        target = half if load > 0.0 else -half
        room = (abs(load) - friction) / max(k_contact + k_tissue, 1e-9)
        o = min(o + room, target) if target > o else max(o - room, target)
    return half if o > half else (-half if o < -half else o)


def _stick_mu(P: Any, B: Any, event: int) -> float:
    excess = P[P_SSMUS] - P[P_SSMUK]
    cv = P[P_SSCV]
    if cv <= 0.0 or excess <= 0.0:
        return P[P_SSMUS]
    sigma = math.sqrt(math.log1p(cv * cv))
    return P[P_SSMUK] + excess * math.exp(sigma * _normal(B[B_STICK], event) - 0.5 * sigma * sigma)


def _frame_acc(P: Any, y: float, ydot: float, force: float) -> float:
    w = P[P_FW]
    return force / P[P_FMASS] - w * w * y - 2.0 * P[P_FZ] * w * ydot


def _velocity_profile(P: Any, x_ref: float, v_ref: float, target_v: float, period: float
                      ) -> tuple[float, float, bool]:
    at_limit = False
    dec = P[P_DECLIM]
    tmax, tmin = P[P_TRAVMAX], P[P_TRAVMIN]
    if v_ref > 0.0 and x_ref + v_ref * v_ref / (2.0 * dec) + v_ref * period >= tmax:
        target_v = min(target_v, 0.0)
        at_limit = True
    elif v_ref < 0.0 and x_ref - v_ref * v_ref / (2.0 * dec) + v_ref * period <= tmin:
        target_v = max(target_v, 0.0)
        at_limit = True
    if x_ref >= tmax and target_v > 0.0:
        target_v, at_limit = 0.0, True
    if x_ref <= tmin and target_v < 0.0:
        target_v, at_limit = 0.0, True
    a = dec if at_limit else P[P_ACCLIM]
    v_new = _ramp(v_ref, target_v, a * period)
    if math.isinf(a):
        x_new = x_ref + v_new * period
    else:
        x_new = x_ref + 0.5 * (v_ref + v_new) * period
    x_new = min(max(x_new, tmin), tmax)
    return x_new, v_new, at_limit


def _position_profile(P: Any, x_ref: float, v_ref: float, target_x: float, vel_limit: float, period: float
                      ) -> tuple[float, float]:
    a = P[P_ACCLIM]
    d = target_x - x_ref
    if abs(d) <= abs(v_ref) * period * 0.5 + 1e-12 and abs(v_ref) <= 2.0 * a * period + 1e-12:
        return target_x, 0.0
    if math.isinf(a):
        v_des = math.copysign(min(vel_limit, abs(d) / period), d)
    else:
        v_des = math.copysign(max(0.0, min(vel_limit, math.sqrt(2.0 * a * abs(d)) - a * period * 0.5)), d)
    v_new = v_des if math.isinf(a) else _ramp(v_ref, v_des, a * period)
    x_new = x_ref + 0.5 * (v_ref + v_new) * period
    if (target_x - x_new) * d <= 0.0:
        return target_x, 0.0
    return x_new, v_new


def _run_ticks(n_ticks: int, cmd_kind: int, cmd_mode: int, cmd_setpoint: float, cmd_vel_limit: float,
               cmd_force_limit: float, F: Any, I: Any, P: Any, Q: Any, G: Any, FL: Any, W: Any, B: Any, SG: Any,
               OF: Any, OI: Any) -> tuple[int, int, bool]:
    """Take a received command, then advance ``n_ticks`` servo ticks; the arithmetic of :func:`sim_plant.rig._run`.

    ``cmd_kind``: 0 no command, 1 a command :func:`sim_plant.axis.check_command` refused, 2 a
    valid one (``cmd_*``: its mode as an int, setpoint and limits). The drive's reaction to it is
    :func:`sim_plant.rig._accept`, done here so a period's call crosses into compiled code once and
    writes no array element from Python. Returns (drive reports, sensor samples, command accepted).
    """
    period = P[P_PERIOD]
    accepted = False
    if cmd_kind == 1:
        I[I_FAULTS] = I[I_FAULTS] | _F_REFUSED
    elif cmd_kind == 2:
        faults = I[I_FAULTS] & _F_NOT_REFUSED_TIMEOUT
        accepted = True
        if faults & _F_FOLLOW:
            if cmd_mode == _DISABLED:  # disabling resets a latched following error (fault reset)
                faults &= ~_F_FOLLOW
            else:
                I[I_FAULTS] = faults | _F_REFUSED
                accepted = False
        if accepted:
            if I[I_MODE] == _DISABLED and cmd_mode != _DISABLED:
                # bumpless enable: start the reference where the axis is
                F[F_XREF], F[F_VREF], F[F_INTEG] = F[F_XMEAS], 0.0, 0.0
            I[I_MODE] = cmd_mode
            F[F_SETPOINT], F[F_VLIM], F[F_FLIM] = cmd_setpoint, cmd_vel_limit, cmd_force_limit
            F[F_LASTCMD] = I[I_TICK] * period
            I[I_FAULTS] = faults
            I[I_HOLDING] = 0
    if n_ticks <= 0:
        return 0, 0, accepted
    h_sub = P[P_HSUB]
    kp, kd, ki = P[P_KP], P[P_KD], P[P_KI]
    alpha = P[P_ALPHA]
    mass = P[P_MASS]
    m_payload = P[P_MPAY]
    res = P[P_RES]
    b_visc = P[P_BVISC]
    timeout = P[P_TIMEOUT]
    ke, kk_c, eta_c, xc = P[P_KE], P[P_KKC], P[P_ETAC], P[P_XC]
    sensor_rate, state_rate = P[P_SRATE], P[P_STRATE]
    n_sub_contact = Q[Q_NSUB]
    kinematic = Q[Q_KIN] != 0
    n_groups = Q[Q_NGROUPS]
    lp = Q[Q_LP] != 0
    any_on = Q[Q_ANY] != 0
    ls_on, ss_on, noise_on, thermal_on, vib_on = Q[Q_LS] != 0, Q[Q_SS] != 0, Q[Q_NOISE] != 0, Q[Q_THERMAL] != 0, \
        Q[Q_VIB] != 0
    slow_on = Q[Q_SLOW] != 0
    n_poles = Q[Q_NPOLES]
    n_gauges = W.shape[0]
    s_list = G[G_S]
    sl_list = G[G_SL]
    g_ks = G[G_KS]
    g_off = G[G_OFF]
    s_trial = np.empty(n_groups)
    tau_slow = P[P_TAUSLOW]
    if slow_on and I[I_SLOWRAW] != 0:
        # the reference keeps the slow arms per strip between calls (RigState.slow_force_n) and sums them
        # into groups at the start of the next call: the same round trip here, so both paths round alike
        n_strips = Q[Q_NSTRIPS]
        for g in range(n_groups):
            tot = 0.0
            for i in range(n_strips):
                if SG[0, i] == g:
                    tot += sl_list[g] * SG[1, i] / G[G_KSLOW, g]
            sl_list[g] = tot

    tick = I[I_TICK]
    x, v, acc = F[F_X], F[F_V], F[F_ACC]
    d_c = F[F_DC]
    f_t, f_c = F[F_FT], F[F_FC]
    t_contact = F[F_TCONTACT]
    t_onset = F[F_TONSET]
    mode = I[I_MODE]
    setpoint, vel_limit, force_limit = F[F_SETPOINT], F[F_VLIM], F[F_FLIM]
    last_cmd = F[F_LASTCMD]
    faults = I[I_FAULTS]
    holding = I[I_HOLDING] != 0
    x_ref, v_ref, integ = F[F_XREF], F[F_VREF], F[F_INTEG]
    x_meas, v_est, f_m = F[F_XMEAS], F[F_VEST], F[F_FM]
    drift = F[F_DRIFT]
    bias = F[F_BIAS]
    k_sample = I[I_KSAMPLE]
    seq = I[I_SEQ]
    gap = I[I_GAP] != 0
    k_report = I[I_KREPORT]
    f_sensor_prev = f_t - f_c - m_payload * acc
    lp_gain = P[P_LPGAIN]
    f_filt = F[F_FFILT]
    if lp:
        if f_filt != f_filt:
            f_filt = f_sensor_prev
        f_sensor_prev = f_filt
    c_pos = F[F_CPOS] if F[F_CPOS] == F[F_CPOS] else x
    b_off = F[F_BOFF]
    t_zero = F[F_TZERO]
    nut = x + _transmission_error(P, x) if ls_on else x
    w_pos = F[F_WPOS] if ss_on else c_pos
    f_ta = F[F_FTA] if ss_on else f_t
    stick_event = I[I_STICKEV]
    stick_mu = F[F_STICKMU]
    k_wrap = 0.0
    if ss_on:
        tot = 0.0
        for i in range(n_groups):
            tot += g_ks[i]
        k_wrap = P[P_SSRATIO] * tot
    sum_gks = 0.0
    for i in range(n_groups):
        sum_gks += g_ks[i]
    fr_y, fr_v = F[F_FRY], F[F_FRV]
    fr_a = 0.0
    fa00, fa01, fa10, fa11, fb0, fb1 = P[P_FA00], P[P_FA01], P[P_FA10], P[P_FA11], P[P_FB0], P[P_FB1]
    if vib_on:
        fr_a = _frame_acc(P, fr_y, fr_v, -f_m)
    k_cable = P[P_FCABLE] if vib_on else 0.0
    cable0 = F[F_CABLE0]
    margin = (P[P_LSBACK] + 2.0 * (P[P_LSPE] + P[P_LSSE])) if ls_on else 0.0
    if any_on:
        f_sensor_prev = f_ta - f_c - m_payload * (acc + fr_a) - k_cable * (c_pos - cable0)
        if lp:
            f_sensor_prev = f_filt
    fe_limit = P[P_FELIM]
    f_lim = min(force_limit, P[P_MOTORLIM])
    acc_lim = P[P_ACCLIM]
    cruise_d = 0.0 if math.isinf(acc_lim) else (vel_limit + 0.5 * acc_lim * period) ** 2 / (2.0 * acc_lim)
    next_ts = k_sample / sensor_rate
    next_tr = k_report / state_rate
    n_ax = 0
    n_smp = 0
    dt_sensor = 1.0 / sensor_rate
    drift_walk = P[P_DRIFTWALK] * math.sqrt(dt_sensor)
    root = math.sqrt(n_gauges)
    white_sigma = P[P_WHITESTD] / root
    sdec = 1.0
    sgain = 0.0

    for _ in range(n_ticks):
        t0 = tick * period
        t1 = t0 + period
        if mode != _DISABLED and not holding and t0 - last_cmd > timeout + _EPS_T:
            holding = True
            faults |= _F_TIMEOUT
        faults &= ~(_F_LIMIT | _F_FORCE)
        if mode == _DISABLED:
            x_ref, v_ref, integ, f_m = x_meas, 0.0, 0.0, 0.0
        else:
            v_ref_prev = v_ref
            if holding:
                v_new = _ramp(v_ref, 0.0, P[P_DECLIM] * period)
                x_ref, v_ref = x_ref + 0.5 * (v_ref + v_new) * period, v_new
            elif mode == _VELOCITY:
                target = max(-vel_limit, min(vel_limit, setpoint))
                x_ref, v_ref, at_lim = _velocity_profile(P, x_ref, v_ref, target, period)
                if at_lim:
                    faults |= _F_LIMIT
            else:
                d = setpoint - x_ref
                if ((v_ref == vel_limit and d > 0.0) or (v_ref == -vel_limit and d < 0.0)) and abs(d) >= cruise_d:
                    x_ref += v_ref * period
                else:
                    x_ref, v_ref = _position_profile(P, x_ref, v_ref, setpoint, vel_limit, period)
            if not kinematic and abs(x_ref - x_meas) > fe_limit:
                faults |= _F_FOLLOW
                holding = True
                x_ref, v_ref = x_meas, v_est
            if kinematic:
                f_m = 0.0
            else:
                # sim_plant.axis.servo_force
                e = x_ref - x_meas
                ff = mass * (v_ref - v_ref_prev) / period
                fs = kp * e + kd * (v_ref - v_est) + ki * integ + ff
                if fs > f_lim:
                    f_m = f_lim
                    faults |= _F_FORCE
                elif fs < -f_lim:
                    f_m = -f_lim
                    faults |= _F_FORCE
                else:
                    f_m = fs
                    integ = integ + e * period
        near = f_c > 0.0 or d_c > 0.0 or (xc - c_pos) < abs(v) * 2.0 * period + 1e-6 + margin
        if kinematic:
            near = near or (xc - x) < abs(x_ref - x) * 2.0 + 1e-9
        n_sub = n_sub_contact if near else 1
        h = h_sub if near else period
        c_row = G_S0 if near else G_F0
        if near:
            cc0, cc1, cc2 = P[P_CCS0], P[P_CCS1], P[P_CCS2]
            decay = P[P_DECS]
        else:
            cc0, cc1, cc2 = P[P_CCF0], P[P_CCF1], P[P_CCF2]
            decay = P[P_DECF]
        x_start = x
        disabled = mode == _DISABLED
        f_static = P[P_STATIC] + (P[P_BRAKE] if disabled else 0.0)
        f_coul = P[P_COUL] + (P[P_BRAKE] if disabled else 0.0)
        if slow_on:
            sdec = P[P_SDECS] if near else P[P_SDECF]
            sgain = tau_slow * (1.0 - sdec) / h
        for j in range(n_sub):
            x0, v0 = x, v
            if kinematic:
                frac = (j + 1) / n_sub
                x1 = x_start + (x_ref - x_start) * frac
                v1 = (x1 - x0) / h
                a1 = 0.0
            else:
                f_drive = f_m + f_ta - f_c - b_visc * v0
                if v0 == 0.0 and abs(f_drive) <= f_static:
                    v1 = 0.0
                else:
                    sgn = (1.0 if v0 > 0.0 else -1.0) if v0 != 0.0 else (1.0 if f_drive > 0.0 else -1.0)
                    v1 = v0 + (f_drive - sgn * f_coul) / mass * h
                    if v0 != 0.0 and v1 * v0 < 0.0:
                        v1 = 0.0
                x1 = x0 + v1 * h
                a1 = (v1 - v0) / h
            cp0 = c_pos
            if ls_on:
                nut1 = x1 + _transmission_error(P, x1)
                held = b_off - (nut1 - nut)
                b_off = _backlash_offset(P, b_off, nut1 - nut, f_ta - f_c, f_static, ke if f_c > 0.0 else 0.0,
                                         k_wrap + sum_gks)
                nut = nut1
                cp1 = cp0 if b_off == held else nut1 + b_off - t_zero
            else:
                cp1 = x1
            wp0 = w_pos
            wp1 = wp0 if ss_on else cp1
            ft_new = 0.0
            dx = wp0 - wp1
            k_taut = 0.0
            for i in range(n_groups):
                e0 = g_off[i] - wp0
                si = G[c_row, i] * s_list[i] + G[c_row + 1, i] * e0 + G[c_row + 2, i] * dx
                s_trial[i] = si
                fi = g_ks[i] * (e0 + dx - si)
                if fi > 0.0:
                    ft_new += fi
                    k_taut += g_ks[i] * (1.0 - G[c_row + 2, i])
            if slow_on:
                acc_slow = 0.0
                for i in range(n_groups):
                    acc_slow += sl_list[i] * sdec + G[G_KSLOW, i] * dx * sgain
                ft_new += acc_slow
            if ss_on:
                fa_new = f_ta - k_wrap * (cp1 - cp0)
                diff = ft_new - fa_new
                if abs(diff) > stick_mu * P[P_SSWRAP] * ft_new:
                    sgn = 1.0 if diff > 0.0 else -1.0
                    target = sgn * (2.0 * P[P_SSMUK] - stick_mu) * P[P_SSWRAP] * ft_new
                    dw = (diff - target) / (k_wrap + k_taut)
                    wp1 = wp0 + dw
                    stick_event += 1
                    stick_mu = _stick_mu(P, B, stick_event)
                    ft_new = 0.0
                    dx = wp0 - wp1
                    for i in range(n_groups):
                        e0 = g_off[i] - wp0
                        si = G[c_row, i] * s_list[i] + G[c_row + 1, i] * e0 + G[c_row + 2, i] * dx
                        s_list[i] = si
                        fi = g_ks[i] * (e0 + dx - si)
                        if fi > 0.0:
                            ft_new += fi
                    if slow_on:
                        acc_slow = 0.0
                        for i in range(n_groups):
                            acc_slow += sl_list[i] * sdec + G[G_KSLOW, i] * dx * sgain
                        ft_new += acc_slow
                    fa_new += k_wrap * dw
                else:
                    for i in range(n_groups):
                        s_list[i] = s_trial[i]
                w_pos = wp1
                f_ta = fa_new if fa_new > 0.0 else 0.0
            else:
                for i in range(n_groups):
                    s_list[i] = s_trial[i]
                w_pos = cp1
                f_ta = ft_new
            if slow_on:
                for i in range(n_groups):
                    sl_list[i] = sl_list[i] * sdec + G[G_KSLOW, i] * dx * sgain
            c_pos = cp1
            p0 = cp0 - xc
            p1 = cp1 - xc
            if d_c == 0.0 and p0 <= 0.0 and p1 <= 0.0:
                x, v, acc, f_t, f_c = x1, v1, a1, ft_new, 0.0
                continue
            q0 = (p0 if p0 > 0.0 else 0.0) - d_c
            if q0 > 0.0 or (f_c > 0.0 and p1 > d_c):
                d_c = cc0 * d_c + cc1 * p0 + cc2 * (p1 - p0)
            elif p1 > d_c:
                r = (d_c - p0) / (p1 - p0) if p1 != p0 else 0.0
                r = min(max(r, 0.0), 1.0)
                if r > 0.0:
                    d_c *= math.exp(-kk_c / eta_c * h * r)
                hr = h * (1.0 - r)
                if hr > 0.0:
                    pr = p0 + (p1 - p0) * r
                    phi, c0, c1 = _step_coefficients(ke, kk_c, eta_c, hr)
                    d_c = phi * d_c + c0 * pr + c1 * (p1 - pr)
                t_onset = t0 + (j + r) * h
                if t_contact != t_contact:
                    t_contact = t_onset
            elif d_c > 0.0:
                d_c *= decay
                if d_c < 1e-15:
                    d_c = 0.0
            q1 = (p1 if p1 > 0.0 else 0.0) - d_c
            fc_new = ke * q1 if q1 > 0.0 else 0.0
            x, v, acc, f_t, f_c = x1, v1, a1, ft_new, fc_new
        xm_new = _round(x / res) * res if res > 0.0 else x
        if kinematic:
            v_est = v
        else:
            v_est = alpha * v_est + (1.0 - alpha) * (xm_new - x_meas) / period
        x_meas = xm_new
        tick += 1
        if vib_on:
            fr_y, fr_v = fa00 * fr_y + fa01 * fr_v + fb0 * -f_m, fa10 * fr_y + fa11 * fr_v + fb1 * -f_m
            fr_a = _frame_acc(P, fr_y, fr_v, -f_m)
        if any_on:
            f_sensor = f_ta - f_c - m_payload * (acc + fr_a) - k_cable * (c_pos - cable0)
        else:
            f_sensor = f_t - f_c - m_payload * acc
        if lp:
            f_filt += lp_gain * (f_sensor - f_filt)
            f_sensor = f_filt
        while next_ts <= t1 + _EPS_T:
            ts = next_ts
            if ts > t0 + _EPS_T or k_sample == 0:
                w = (ts - t0) / period
                if w > 1.0 - 1e-9:
                    ftrue = f_sensor
                elif w <= 0.0:
                    ftrue = f_sensor_prev
                else:
                    ftrue = f_sensor_prev + (f_sensor - f_sensor_prev) * w
                if k_sample > 0:
                    drift += P[P_DRIFTRATE] * dt_sensor + drift_walk * _normal(B[B_DRIFT], k_sample)
                if P[P_DROPP] > 0.0 and _uniform(B[B_DROP], k_sample) < P[P_DROPP]:
                    gap = True
                else:
                    if thermal_on:
                        tau = P[P_TDTAU]
                        warm = P[P_TDWARM] * (math.exp(-P[P_TDT0] / tau) - math.exp(-(P[P_TDT0] + ts) / tau))
                        ftrue += P[P_TDCOEFF] * (warm + P[P_TDAMB] * ts)
                    if noise_on:
                        f_flicker = 0.0
                        for i in range(n_poles):
                            y = FL[0, i] * FL[2, i] + FL[1, i] * _normal(B[B_FLICKER], k_sample * 8 + i)
                            FL[2, i] = y
                            f_flicker += y
                        # sim_plant.disturbances.gauge_reading_n
                        force = ftrue + bias + drift + f_flicker
                        share = force / n_gauges
                        g_out = 0.0
                        for jg in range(n_gauges):
                            y = share + white_sigma * _normal(B[B_WHITE], k_sample * 16 + jg)
                            c = P[P_COUNTN] * W[jg] / root
                            g_out += c * _round(y / c) if c > 0.0 else y
                        ftrue = g_out - bias - drift
                    # sim_plant.sensor.measure
                    yv = ftrue + bias + drift
                    if P[P_NOISESTD] > 0.0:
                        yv += P[P_NOISESTD] * _normal(B[B_NOISE], k_sample)
                    if P[P_SRES] > 0.0:
                        yv = _round(yv / P[P_SRES]) * P[P_SRES]
                    flags = 0
                    if yv >= P[P_SRANGE]:
                        yv, flags = P[P_SRANGE], _SATURATED
                    elif yv <= -P[P_SRANGE]:
                        yv, flags = -P[P_SRANGE], _SATURATED
                    if gap:
                        flags |= _GAP_BEFORE
                        gap = False
                    row = Q[Q_NAXISCAP] + n_smp
                    OF[row, 0] = ts
                    OF[row, 1] = yv
                    OI[row, 0] = seq
                    OI[row, 1] = flags
                    n_smp += 1
                    seq += 1
            k_sample += 1
            next_ts = k_sample / sensor_rate
        f_sensor_prev = f_sensor
        while next_tr <= t1 + _EPS_T:
            OF[n_ax, 0] = next_tr
            OF[n_ax, 1] = x_meas
            OF[n_ax, 2] = v_est
            OF[n_ax, 3] = f_m
            OI[n_ax, 0] = faults
            n_ax += 1
            k_report += 1
            next_tr = k_report / state_rate

    F[F_X], F[F_V], F[F_ACC], F[F_DC], F[F_FT], F[F_FC] = x, v, acc, d_c, f_t, f_c
    F[F_TCONTACT], F[F_TONSET] = t_contact, t_onset
    F[F_XREF], F[F_VREF], F[F_INTEG], F[F_XMEAS], F[F_VEST], F[F_FM] = x_ref, v_ref, integ, x_meas, v_est, f_m
    F[F_DRIFT] = drift
    F[F_FFILT] = f_filt if lp else math.nan
    F[F_CPOS] = c_pos if any_on else math.nan
    F[F_BOFF] = b_off
    F[F_WPOS] = w_pos if ss_on else math.nan
    F[F_FTA] = f_ta if ss_on else math.nan
    F[F_STICKMU] = stick_mu
    F[F_FRY], F[F_FRV] = fr_y, fr_v
    I[I_TICK], I[I_FAULTS], I[I_HOLDING] = tick, faults, 1 if holding else 0
    I[I_KSAMPLE], I[I_SEQ], I[I_GAP], I[I_KREPORT], I[I_STICKEV] = k_sample, seq, 1 if gap else 0, k_report, \
        stick_event
    I[I_SLOWRAW] = 1 if slow_on else 0
    return n_ax, n_smp, accepted


# columns of _run_periods' outputs
(R_T, R_XMEAS, R_XREF, R_VREF, R_ONSET, N_R) = range(6)  # per period (RP)
(S_T, S_VAL, S_POS, S_VEL, N_S) = range(5)  # per delivered sample (RS; RI: seq, flag bits)
# _run_periods' scalars in and out (X): the drive's latest report, the contact as a commander sees it
X_POS, X_VEL, X_CONTACT = range(3)


def _deliver(RS: Any, RI: Any, n_out: int, PS: Any, PI: Any, i: int, pos: float, vel: float) -> int:
    # pending sample i, with the drive's report (pos, vel), into delivered row n_out; the next row
    RS[n_out, S_T], RS[n_out, S_VAL], RS[n_out, S_POS], RS[n_out, S_VEL] = PS[i, 0], PS[i, 1], pos, vel
    RI[n_out, 0], RI[n_out, 1] = PI[i, 0], PI[i, 1]
    return n_out + 1


def _run_periods(t_end: Any, kind: Any, mode: Any, setpoint: Any, vel_limit: Any, force_limit: Any,
                 reach_x: float, stop_t: float, armed_s: float, post_s: float, servo_rate: float,
                 latency: float, max_ticks: int, X: Any, PE: Any, PS: Any, PI: Any, n_pending: int,
                 F: Any, I: Any, P: Any, Q: Any, G: Any, FL: Any, W: Any, B: Any, SG: Any, OF: Any, OI: Any,
                 RP: Any, RS: Any, RI: Any) -> tuple[int, int, int, int, int]:
    """Many command periods in one call: what a loop of :meth:`RigEngine.advance_samples` calls does.

    Period ``k`` applies the command ``kind[k]`` … ``force_limit[k]`` (as :func:`_run_ticks` takes
    it) and runs to ``t_end[k]``; the samples it delivers (after the sensor latency, each with the
    drive's latest report before it: :meth:`RigEngine.advance_samples`' rule, operation for
    operation) go to ``RS`` / ``RI``, and the state a commander reads after it (tick time,
    ``x_meas``, ``x_ref``, ``v_ref``, contact onset) to ``RP[k]``. ``PE`` / ``PS`` / ``PI`` hold the
    samples not yet delivered (emit time; t, value; seq, flag bits), ``n_pending`` of them at the
    start. ``X`` carries the drive's latest report and the contact: the first onset at or after
    ``armed_s`` seen after a period (NaN: none yet).

    Stops after the first period after which ``x_ref == reach_x`` and ``v_ref == 0``, or the tick
    time ``>= stop_t``, or the contact is known and ``tick / servo_rate >= contact + post_s``.
    Returns (periods run, samples delivered, samples still pending, index of the last period whose
    command was accepted or -1, 0 — or -1 there when a period has more than ``max_ticks`` ticks, what
    ``OF`` / ``OI`` hold).
    """
    period = P[P_PERIOD]
    cap = Q[Q_NAXISCAP]
    head = 0
    tail = n_pending
    n_out = 0
    last_accepted = -1
    pos, vel, contact = X[X_POS], X[X_VEL], X[X_CONTACT]
    n = t_end.shape[0]
    done = 0
    for k in range(n):
        tick = I[I_TICK]
        n_ticks = int(math.floor((t_end[k] - tick * period) / period + 1e-7))
        n_run = n_ticks if n_ticks > 0 else 0
        if n_run > max_ticks:
            X[X_POS], X[X_VEL], X[X_CONTACT] = pos, vel, contact
            return done, n_out, tail - head, last_accepted, -1
        n_ax, n_smp = 0, 0
        if n_ticks > 0 or kind[k] != 0:
            n_ax, n_smp, accepted = _run_ticks(n_run, kind[k], mode[k], setpoint[k], vel_limit[k], force_limit[k],
                                               F, I, P, Q, G, FL, W, B, SG, OF, OI)
            if accepted:
                last_accepted = k
        for i in range(n_smp):
            row = cap + i
            PE[tail] = OF[row, 0] + latency
            PS[tail, 0] = OF[row, 0]
            PS[tail, 1] = OF[row, 1]
            PI[tail, 0] = OI[row, 0]
            PI[tail, 1] = OI[row, 1]
            tail += 1
        if n_ticks > 0:
            limit = (I[I_TICK] - 1) * period + period + _EPS_T
            j = 0
            while head < tail and PE[head] <= limit:
                while j < n_ax and OF[j, 0] <= PE[head]:
                    pos, vel = OF[j, 1], OF[j, 2]
                    j += 1
                n_out = _deliver(RS, RI, n_out, PS, PI, head, pos, vel)
                head += 1
            if n_ax > 0:
                pos, vel = OF[n_ax - 1, 1], OF[n_ax - 1, 2]
        while head < tail and PE[head] <= t_end[k] + _EPS_T:
            n_out = _deliver(RS, RI, n_out, PS, PI, head, pos, vel)
            head += 1
        tick = I[I_TICK]
        onset = F[F_TONSET]
        RP[k, R_T], RP[k, R_XMEAS], RP[k, R_XREF], RP[k, R_VREF], RP[k, R_ONSET] = (
            tick * period, F[F_XMEAS], F[F_XREF], F[F_VREF], onset)
        done = k + 1
        if contact != contact and onset == onset and onset >= armed_s:
            contact = onset
        if F[F_XREF] == reach_x and F[F_VREF] == 0.0:
            break
        if tick * period >= stop_t:
            break
        if contact == contact and tick / servo_rate >= contact + post_s:
            break
    # what is still pending moves to the front, for the caller to take back
    for i in range(tail - head):
        PE[i] = PE[head + i]
        PS[i, 0], PS[i, 1] = PS[head + i, 0], PS[head + i, 1]
        PI[i, 0], PI[i, 1] = PI[head + i, 0], PI[head + i, 1]
    X[X_POS], X[X_VEL], X[X_CONTACT] = pos, vel, contact
    return done, n_out, tail - head, last_accepted, 0


_KERNEL: Callable[..., tuple[int, int, bool]] | None = None
_BATCH: Callable[..., tuple[int, int, int, int, int]] | None = None
_TRIED = False

#: ``SimRig(fast=None)`` in ``auto`` mode switches to the kernel once this process has stepped this many
#: servo ticks on the reference path (30 s at 2 kHz): loading numba and the cached kernel costs 0.6–1.5 s
#: per process (numba's registries import scipy.linalg), which one 10 s session does not win back, while
#: a batch of runs does many times over (benchmarks/sim_speed.py, "jit")
AUTO_AFTER_TICKS = 60_000
_reference_ticks = 0


def mode() -> str:
    """``FRACTURE_TELEOP_JIT``: ``0`` off (reference always), ``1`` on (compiled whenever numba is there), else auto."""
    value = os.environ.get("FRACTURE_TELEOP_JIT", "auto").strip().lower()
    if value in ("0", "no", "off", "false"):
        return "off"
    if value in ("1", "yes", "on", "true"):
        return "on"
    return "auto"


@contextlib.contextmanager
def prefer_compiled() -> Iterator[None]:
    """A batch's choice: compile from the first rig on, here and in the worker processes started inside.

    Sets ``FRACTURE_TELEOP_JIT=1`` for the ``with`` block unless the user set the variable (their
    choice stands); restored afterwards (a command run in-process, as the tests do, leaves no trace).
    Loads the kernel here first (:func:`warm`), so forked workers share it.
    """
    if "FRACTURE_TELEOP_JIT" in os.environ:
        if mode() == "on":
            warm()
        yield
        return
    os.environ["FRACTURE_TELEOP_JIT"] = "1"
    try:
        warm()
        yield
    finally:
        os.environ.pop("FRACTURE_TELEOP_JIT", None)


def warm() -> None:
    """Load (or, into an empty cache, compile) the kernel's machine code in this process now.

    Called before a batch starts its worker processes: forked workers inherit the loaded code, so
    it is loaded once (about 1 s) or compiled once (about 15 s on a fresh install), not in every
    worker. Does nothing without numba.
    """
    k = kernel()
    if k is None:
        return
    # arrays of the kernel's types (no rig needed: sim_plant.rig imports this module); rates and the
    # acceleration limit non-zero because the call's preamble divides by them; zero ticks: nothing steps
    P = np.zeros(N_P)
    P[P_PERIOD] = P[P_SRATE] = P[P_STRATE] = P[P_ACCLIM] = P[P_DECLIM] = 1.0
    Q = np.zeros(N_Q, dtype=np.int64)
    Q[Q_NGROUPS] = 1
    k(0, 0, 0, 0.0, 0.0, 0.0, np.zeros(N_F), np.zeros(N_I, dtype=np.int64), P, Q, np.zeros((N_G, 1)),
      np.zeros((3, 1)), np.ones(1),
      np.zeros(N_B, dtype=np.uint64), np.zeros((2, 1)), np.zeros((4, 4)), np.zeros((4, 2), dtype=np.int64))


def note_reference_ticks(n: int) -> None:
    """Count servo ticks stepped on the reference path (what ``auto`` mode decides on)."""
    global _reference_ticks
    _reference_ticks += n


def auto_compiled() -> bool:
    """Whether a new ``SimRig(fast=None)`` (or one in auto mode now) should step the compiled kernel."""
    m = mode()
    if m == "off":
        return False
    if m == "on" or _KERNEL is not None or _reference_ticks >= AUTO_AFTER_TICKS:
        return available()
    return False


def kernel() -> Callable[..., tuple[int, int, bool]] | None:
    """The compiled tick loop, or None when numba is missing or switched off (first call compiles or loads)."""
    global _KERNEL, _TRIED
    if _TRIED:
        return _KERNEL
    _TRIED = True
    if mode() == "off":
        return None
    try:
        import numba
    except ImportError:
        return None
    jit = numba.njit(cache=True, nogil=True)
    g = globals()
    for name in ("_uniform", "_normal", "_round", "_ramp", "_step_coefficients", "_transmission_error",
                 "_backlash_offset", "_stick_mu", "_frame_acc", "_velocity_profile", "_position_profile",
                 "_deliver"):
        g[name] = jit(g[name])
    _KERNEL = g["_run_ticks"] = jit(_run_ticks)  # a global dispatcher: _run_periods calls it compiled
    return _KERNEL


def batch_kernel() -> Callable[..., tuple[int, int, int, int, int]] | None:
    """:func:`_run_periods` compiled (loaded on first use), or None when :func:`kernel` is None."""
    global _BATCH
    if _BATCH is None and kernel() is not None:
        import numba

        _BATCH = numba.njit(cache=True, nogil=True)(_run_periods)
    return _BATCH


def available() -> bool:
    """True when the compiled path can run (numba importable and not switched off)."""
    return kernel() is not None


class RigEngine:
    """The rig's state held in arrays between calls, stepped by the compiled kernel.

    Build it from a :class:`sim_plant.rig_model.RigState` (:meth:`from_state`),
    :meth:`advance` it like :func:`sim_plant.rig.rig_step`, and read the state
    back with :meth:`to_state` (built only when asked).
    """

    def __init__(self, state: Any, params: Any) -> None:
        from sim_plant import disturbances as dm
        from sim_plant.rig_model import RigReadout, RigTruth, step_plan

        self._truth_type = RigTruth  # imported once: a function-level import costs ~1.5 µs per call
        self._readout_type = RigReadout
        k = kernel()
        if k is None:
            raise RuntimeError("the compiled rig kernel is not available")
        self._kernel = k
        self.params = params
        spec = state.specimen
        plan = step_plan(params, spec)
        self._plan = plan
        ap, sp, cp, dist = params.axis, params.sensor, params.contact, params.disturbances
        ls, ss, sno, tdr, fvb = dist.lead_screw, dist.stick_slip, dist.sensor_noise, dist.thermal, dist.vibration
        self.seed = state.seed
        self.specimen = spec
        P = np.zeros(N_P)
        period = plan.period
        P[P_PERIOD], P[P_HSUB] = period, plan.h_sub
        P[P_KP], P[P_KD], P[P_KI] = plan.gains
        P[P_ALPHA], P[P_MASS], P[P_MPAY], P[P_RES] = plan.alpha, ap.mass_kg, ap.payload_mass_kg, ap.encoder_resolution_m
        P[P_BVISC], P[P_TIMEOUT] = ap.viscous_n_s_per_m, ap.command_timeout_s
        P[P_KE], P[P_KKC], P[P_ETAC], P[P_XC] = (cp.k_elastic_n_per_m, cp.k_kelvin_n_per_m, cp.eta_n_s_per_m,
                                                 cp.contact_pos_m)
        P[P_CCF0], P[P_CCF1], P[P_CCF2] = plan.cc_full
        P[P_CCS0], P[P_CCS1], P[P_CCS2] = plan.cc_sub
        P[P_DECF], P[P_DECS] = plan.decay_full, plan.decay_sub
        P[P_SRATE], P[P_STRATE] = sp.rate_hz, ap.state_rate_hz
        lp = sp.lowpass_hz > 0.0
        P[P_LPGAIN] = -math.expm1(-2.0 * math.pi * sp.lowpass_hz * period) if lp else 1.0
        P[P_FELIM], P[P_MOTORLIM] = ap.following_error_limit_m, ap.motor_force_limit_n
        P[P_ACCLIM], P[P_DECLIM] = ap.accel_limit_mps2, ap.decel_limit_mps2
        P[P_TRAVMIN], P[P_TRAVMAX] = ap.travel_min_m, ap.travel_max_m
        P[P_STATIC], P[P_COUL], P[P_BRAKE] = ap.static_friction_n, ap.coulomb_n, ap.brake_force_n
        P[P_TAUSLOW], P[P_SDECF], P[P_SDECS] = spec.tau_slow_s, plan.slow_decay_full, plan.slow_decay_sub
        P[P_DRIFTRATE], P[P_DRIFTWALK], P[P_DROPP] = sp.drift_rate_n_per_s, sp.drift_walk_n_per_sqrt_s, \
            sp.drop_probability
        P[P_NOISESTD], P[P_SRES], P[P_SRANGE] = sp.noise_std_n, sp.resolution_n, sp.range_n
        P[P_LSLEAD], P[P_LSPE], P[P_LSSE], P[P_LSSPR], P[P_LSBACK] = (ls.lead_m, ls.periodic_error_m, ls.step_error_m,
                                                                      float(ls.steps_per_rev), ls.backlash_m)
        P[P_PH0], P[P_PH1] = dm.screw_phases(self.seed) if ls.enabled else (0.0, 0.0)
        P[P_SSWRAP], P[P_SSMUS], P[P_SSMUK], P[P_SSCV], P[P_SSRATIO] = (
            ss.wrap_angle_rad, ss.mu_static, ss.mu_kinetic, ss.mu_static_cv, ss.segment_stiffness_ratio)
        P[P_WHITESTD], P[P_COUNTN] = sno.white_std_n, sno.count_n
        P[P_TDCOEFF], P[P_TDWARM], P[P_TDTAU], P[P_TDT0], P[P_TDAMB] = (
            tdr.coeff_n_per_k, tdr.warmup_k, tdr.warmup_tau_s, tdr.time_since_power_on_s, tdr.ambient_rate_k_per_s)
        P[P_FW], P[P_FZ], P[P_FMASS], P[P_FCABLE] = (2.0 * math.pi * fvb.frame_hz, fvb.frame_damping,
                                                     fvb.frame_mass_kg, fvb.cable_stiffness_n_per_m)
        (P[P_FA00], P[P_FA01], P[P_FA10], P[P_FA11]), (P[P_FB0], P[P_FB1]) = plan.frame_ad, plan.frame_bd
        self.P = P
        n_groups = len(plan.members)
        self._ticks_per_s = ap.servo_rate_hz
        self._contact_pos_m = cp.contact_pos_m
        self._payload_kg = ap.payload_mass_kg
        # output capacity per kernel call: chunks of at most _CHUNK ticks
        self._chunk = 4096
        self._latency_s = sp.latency_s
        #: (pos_m, vel_mps) of the drive's latest report (NaN before the first): SimRig.drive_report
        self.drive_report: tuple[float, float] = (math.nan, math.nan)
        n_ax_cap = int(self._chunk * period * ap.state_rate_hz) + 4
        n_smp_cap = int(self._chunk * period * sp.rate_hz) + 4
        Q = np.zeros(N_Q, dtype=np.int64)
        Q[Q_NSUB], Q[Q_KIN], Q[Q_NGROUPS], Q[Q_LP] = ap.contact_substeps, int(ap.kinematic), n_groups, int(lp)
        Q[Q_ANY], Q[Q_LS], Q[Q_SS], Q[Q_NOISE], Q[Q_THERMAL], Q[Q_VIB] = (
            int(dist.any_enabled), int(ls.enabled), int(ss.enabled), int(sno.enabled), int(tdr.enabled),
            int(fvb.enabled))
        Q[Q_SLOW] = int(bool(plan.g_kslow))
        Q[Q_NPOLES] = len(sno.flicker_tau_s) if sno.enabled else 0
        Q[Q_NSTRIPS] = spec.n
        Q[Q_NAXISCAP], Q[Q_NSAMPLECAP] = n_ax_cap, n_smp_cap
        self._sample_row = n_ax_cap  # the kernel writes the sensor samples from this row of OF / OI on
        self.Q = Q
        G = np.zeros((N_G, n_groups))
        G[G_KS], G[G_OFF] = plan.g_ks, plan.g_off
        G[G_F0:G_F2 + 1] = np.array(plan.g_full).T
        G[G_S0:G_S2 + 1] = np.array(plan.g_sub).T
        if plan.g_kslow:
            G[G_KSLOW] = plan.g_kslow
        self.G = G
        SG = np.zeros((2, spec.n))
        SG[0] = plan.group_index
        if spec.k_slow:
            SG[1] = spec.k_slow
        self.SG = SG
        n_poles = len(sno.flicker_tau_s)
        FL = np.zeros((3, n_poles))
        if sno.enabled:
            coef = dm.flicker_coefficients(sno, sp.rate_hz)
            FL[0] = [a for a, _ in coef]
            FL[1] = [b for _, b in coef]
        self.FL = FL
        self.W = np.array(sno.gauge_weights, dtype=float)
        from sim_plant.random_streams import _MASK, _splitmix64

        s0 = _splitmix64(self.seed & _MASK)
        self.B = np.array([_splitmix64(s0 ^ stream) for stream in _STREAMS], dtype=np.uint64)
        self.OF = np.zeros((n_ax_cap + n_smp_cap, 4))
        self.OI = np.zeros((n_ax_cap + n_smp_cap, 2), dtype=np.int64)
        self.F = np.zeros(N_F)
        self.I = np.zeros(N_I, dtype=np.int64)
        self._faults: dict[int, DriveFault] = {}
        self._flags: dict[int, SensorFlag] = {}
        self.load(state)

    # -- state in and out ------------------------------------------------------------------------------------

    def load(self, state: Any) -> None:
        """Take over every field of ``state`` (a RigState of this engine's specimen and seed)."""
        F, I_ = self.F, self.I
        F[F_X], F[F_V], F[F_ACC], F[F_DC] = state.pos_m, state.vel_mps, state.accel_mps2, state.contact_d
        F[F_FT], F[F_FC], F[F_TCONTACT], F[F_TONSET] = (state.tissue_force_n, state.contact_force_n,
                                                        state.contact_time_s, state.contact_onset_s)
        F[F_SETPOINT], F[F_VLIM], F[F_FLIM], F[F_LASTCMD] = (state.setpoint, state.vel_limit_mps, state.force_limit_n,
                                                             state.last_command_s)
        F[F_XREF], F[F_VREF], F[F_INTEG], F[F_XMEAS], F[F_VEST], F[F_FM] = (
            state.x_ref, state.v_ref, state.integ, state.x_meas, state.v_est, state.motor_force_n)
        F[F_DRIFT], F[F_BIAS], F[F_FFILT] = state.sensor_drift_n, state.sensor_bias_n, state.sensor_filter_n
        F[F_CPOS], F[F_BOFF], F[F_WPOS], F[F_FTA] = (state.carriage_pos_m, state.backlash_offset_m, state.wrap_m,
                                                     state.tissue_sensor_force_n)
        F[F_STICKMU], F[F_FRY], F[F_FRV], F[F_CABLE0], F[F_TZERO] = (
            state.stick_mu, state.frame_y_m, state.frame_v_mps, state.cable_origin_m, state.transmission_zero_m)
        I_[I_TICK], I_[I_MODE], I_[I_FAULTS], I_[I_HOLDING] = (state.tick, int(state.mode), int(state.faults),
                                                               int(state.holding))
        I_[I_KSAMPLE], I_[I_SEQ], I_[I_GAP], I_[I_KREPORT], I_[I_STICKEV] = (
            state.next_sample, state.sample_seq, int(state.gap_pending), state.next_state_report, state.stick_event)
        I_[I_SLOWRAW] = 0  # G_SL holds the per-strip arms summed per group, as the reference's call starts
        members = self._plan.members
        self.G[G_S] = [state.strip_s[m[0]] for m in members]
        if self._plan.g_kslow:
            self.G[G_SL] = [sum(state.slow_force_n[i] for i in m) for m in members]
        self._slow_per_strip = state.slow_force_n
        if self.Q[Q_NPOLES]:
            self.FL[2] = state.flicker
        self._flicker_empty = not state.flicker
        self.mode = state.mode
        self.last_command_seq = state.last_command_seq
        self.pending: deque[tuple[float, ForceSample]] = deque(state.pending)
        self._tick = int(state.tick)  # I[I_TICK] mirrored: a numpy scalar read costs more than an attribute

    def to_state(self) -> Any:
        """The current state as a :class:`sim_plant.rig_model.RigState` (equal to the reference path's)."""
        from sim_plant.rig_model import RigState

        F, I_ = self.F.tolist(), self.I.tolist()  # one conversion each: numpy scalar reads cost more
        plan, spec = self._plan, self.specimen
        s_list = self.G[G_S].tolist()
        if plan.g_kslow and I_[I_SLOWRAW]:
            sl = self.G[G_SL].tolist()
            slow = tuple(sl[gi] * spec.k_slow[i] / plan.g_kslow[gi] for i, gi in enumerate(plan.group_index))
        else:
            slow = self._slow_per_strip
        tick = I_[I_TICK]
        return RigState(
            tick, self.seed, spec, F[F_X], F[F_V], F[F_ACC], tuple(s_list[gi] for gi in plan.group_index), F[F_DC],
            F[F_FT], F[F_FC], F[F_TCONTACT], F[F_TONSET], self.mode, F[F_SETPOINT], F[F_VLIM], F[F_FLIM],
            F[F_LASTCMD], self.last_command_seq, self._fault(I_[I_FAULTS]), bool(I_[I_HOLDING]), F[F_XREF],
            F[F_VREF], F[F_INTEG], F[F_XMEAS], F[F_VEST], F[F_FM], F[F_BIAS], F[F_DRIFT], I_[I_KSAMPLE], I_[I_SEQ],
            bool(I_[I_GAP]), tuple(self.pending), I_[I_KREPORT], tick * plan.period, F[F_FFILT], F[F_CPOS],
            F[F_BOFF], F[F_WPOS], F[F_FTA], I_[I_STICKEV], F[F_STICKMU],
            () if self._flicker_empty else tuple(self.FL[2].tolist()),
            F[F_FRY], F[F_FRV], F[F_CABLE0], F[F_TZERO], slow,
        )

    def readout(self, rig: Any) -> Any:
        """A :class:`sim_plant.rig_model.RigReadout` of the current state (``rig``: the SimRig it reads)."""
        F = self.F.tolist()  # Python floats, as to_state's
        tick = self._tick
        return self._readout_type(rig, tick, tick * self._plan.period, F[F_XMEAS], F[F_XREF], F[F_VREF],
                                  F[F_TONSET])

    def _fault(self, bits: int) -> DriveFault:
        fe = self._faults.get(bits)
        if fe is None:
            fe = self._faults[bits] = DriveFault(bits)
        return fe

    # -- stepping --------------------------------------------------------------------------------------------

    @property
    def tick(self) -> int:
        return self._tick

    @property
    def t_s(self) -> float:
        return self._tick * self._plan.period

    def _command_args(self, cmd: Any) -> tuple[int, int, float, float, float]:
        """The kernel's command arguments: (kind, mode, setpoint, vel limit, force limit); see :func:`_run_ticks`."""
        if cmd is None:
            return 0, 0, 0.0, 0.0, 0.0
        if _check_command(cmd, self.params.axis) is not None:
            return 1, 0, 0.0, 0.0, 0.0
        return 2, int(cmd.mode), float(cmd.setpoint), float(cmd.vel_limit_mps), float(cmd.force_limit_n)

    def _accepted(self, cmd: Any) -> None:
        # what the kernel took over, on the Python side: the mode as the enum (for the reports) and the seq
        self.mode = cmd.mode if type(cmd.mode) is AxisMode else AxisMode(cmd.mode)
        self.last_command_seq = cmd.seq

    def accept(self, cmd: Any) -> None:
        """:func:`sim_plant.rig._accept` on the engine's state (no time passes)."""
        if self._kernel(0, *self._command_args(cmd), self.F, self.I, self.P, self.Q, self.G, self.FL, self.W,
                        self.B, self.SG, self.OF, self.OI)[2]:
            self._accepted(cmd)

    def _step(self, command: Any, t_s: float) -> tuple[list[list[float]], list[int]]:
        """Apply ``command``, run the kernel to ``t_s``; the drive reports (t, x, v, f) and their fault bits.

        The samples go to ``self.pending`` (with their delivery time).
        """
        period = self._plan.period
        tick = self._tick
        n_ticks = int(math.floor((t_s - tick * period) / period + 1e-7))
        kind, mode, setpoint, vel_limit, force_limit = self._command_args(command)
        F, I_, P, Q, G, FL, W, B, SG, OF, OI = (self.F, self.I, self.P, self.Q, self.G, self.FL, self.W, self.B,
                                                self.SG, self.OF, self.OI)
        n = min(n_ticks, self._chunk) if n_ticks > 0 else 0
        n_ax, n_smp, accepted = self._kernel(n, kind, mode, setpoint, vel_limit, force_limit, F, I_, P, Q, G, FL,
                                             W, B, SG, OF, OI)
        if accepted:
            self._accepted(command)
        rows: list[list[float]] = []
        bits: list[int] = []
        while True:
            tick += n
            n_ticks -= n
            if n_ax:
                rows.extend(OF[:n_ax].tolist())
                bits.extend(OI[:n_ax, 0].tolist())
            if n_smp:
                self._take_samples(n_smp)
            if n_ticks <= 0:
                break
            n = min(n_ticks, self._chunk)
            n_ax, n_smp, _ = self._kernel(n, 0, 0, 0.0, 0.0, 0.0, F, I_, P, Q, G, FL, W, B, SG, OF, OI)
        self._tick = tick
        return rows, bits

    def _take_samples(self, n_smp: int) -> None:
        cap = self._sample_row
        latency = self._latency_s
        flag = self._flag
        append = self.pending.append
        for (ts, val, _, _), (seq, bits) in zip(self.OF[cap:cap + n_smp].tolist(), self.OI[cap:cap + n_smp].tolist()):
            append((ts + latency, ForceSample(ts, val, seq, flag(bits))))

    def advance(self, command: Any, t_s: float, axis_states: bool = True) -> list[ForceSample | AxisState]:
        """:func:`sim_plant.rig.rig_step` on the engine's state: apply ``command``, run to ``t_s``.

        ``axis_states=False`` leaves the drive's AxisState reports out (the
        same list, filtered: for callers that keep only the force samples).
        """
        period = self._plan.period
        tick = self._tick
        n_ticks = int(math.floor((t_s - tick * period) / period + 1e-7))
        out: list[ForceSample | AxisState] = []
        pending = self.pending
        if n_ticks == 2:
            # one 1 ms period at the 2 kHz servo rate: a closed-loop session's call, one report and at most
            # one sample (the general path below does the same, with lists)
            kind, mode, setpoint, vel_limit, force_limit = self._command_args(command)
            OF, OI = self.OF, self.OI
            n_ax, n_smp, accepted = self._kernel(2, kind, mode, setpoint, vel_limit, force_limit, self.F, self.I,
                                                 self.P, self.Q, self.G, self.FL, self.W, self.B, self.SG, OF, OI)
            if accepted:
                self._accepted(command)
            self._tick = tick + 2
            if n_smp:
                self._take_samples(n_smp)
            if n_ax == 1:
                t, xm, ve, fm = OF[0].tolist()
                self.drive_report = (xm, ve)
                limit = (tick + 1) * period + period + _EPS_T
                if not axis_states:
                    while pending and pending[0][0] <= limit:
                        out.append(pending.popleft()[1])
                else:
                    report: AxisState | None = AxisState(t, xm, ve, fm, self.mode, self._fault(int(OI[0, 0])))
                    while pending and pending[0][0] <= limit:
                        emit_s, sample = pending.popleft()
                        if report is not None and t <= emit_s:
                            out.append(report)
                            report = None
                        out.append(sample)
                    if report is not None:
                        out.append(report)
                while pending and pending[0][0] <= t_s + _EPS_T:
                    out.append(pending.popleft()[1])
                return out
            rows, bits = [OF[i].tolist() for i in range(n_ax)], OI[:n_ax, 0].tolist()
        elif n_ticks > 0 or command is not None:
            rows, bits = self._step(command, t_s)
        else:
            rows, bits = [], []
        if n_ticks > 0:
            if rows:
                self.drive_report = (rows[-1][1], rows[-1][2])
            # deliver in time order: what the reference's per-tick delivery and its sort produce
            # (its last tick ends at t0 + period, computed as here)
            limit = (self._tick - 1) * period + period + _EPS_T
            if not rows or not axis_states:
                while pending and pending[0][0] <= limit:
                    out.append(pending.popleft()[1])
            else:
                mode = self.mode
                fault = self._fault
                k = 0
                n_items = len(rows)
                while pending and pending[0][0] <= limit:
                    emit_s, sample = pending.popleft()
                    while k < n_items and rows[k][0] <= emit_s:
                        t, xm, ve, fm = rows[k]
                        out.append(AxisState(t, xm, ve, fm, mode, fault(bits[k])))
                        k += 1
                    out.append(sample)
                out.extend(AxisState(t, xm, ve, fm, mode, fault(b)) for (t, xm, ve, fm), b in zip(rows[k:], bits[k:]))
        while pending and pending[0][0] <= t_s + _EPS_T:
            out.append(pending.popleft()[1])
        return out

    def advance_samples(self, command: Any, t_s: float) -> list[tuple[ForceSample, float, float]]:
        """:meth:`advance` keeping only the force samples, each with the drive's latest report before it.

        Each item is (sample, pos_m, vel_mps): the position and velocity of the last AxisState
        :meth:`advance` would have delivered before the sample (NaN before the first report), what a
        slave steps its detector with. No AxisState is built.
        """
        period = self._plan.period
        n_ticks = int(math.floor((t_s - self._tick * period) / period + 1e-7))
        rows, _ = self._step(command, t_s) if n_ticks > 0 or command is not None else ([], [])
        out: list[tuple[ForceSample, float, float]] = []
        pending = self.pending
        pos, vel = self.drive_report
        if n_ticks > 0:
            limit = (self._tick - 1) * period + period + _EPS_T
            k = 0
            n_items = len(rows)
            while pending and pending[0][0] <= limit:
                emit_s, sample = pending.popleft()
                while k < n_items and rows[k][0] <= emit_s:
                    pos, vel = rows[k][1], rows[k][2]
                    k += 1
                out.append((sample, pos, vel))
            if rows:
                pos, vel = rows[-1][1], rows[-1][2]
                self.drive_report = (pos, vel)
        while pending and pending[0][0] <= t_s + _EPS_T:
            out.append((pending.popleft()[1], pos, vel))
        return out

    def run_periods(self, t_end_s: Any, commands: Any, reach_x: float, stop_t: float, armed_s: float,
                    post_s: float, contact_s: float) -> Any:
        """:func:`_run_periods` on the engine's state: :meth:`sim_plant.rig.SimRig.run_periods`' compiled path."""
        from sim_plant.rig_model import PeriodRun

        batch = batch_kernel()
        assert batch is not None  # an engine exists only when the kernel does
        t_end = np.ascontiguousarray(t_end_s, dtype=float)
        n = t_end.shape[0]
        checked: dict[int, tuple[int, int, float, float, float]] = {}
        args = []
        for cmd in commands:  # one check per distinct command object: a held command is checked once
            a = checked.get(id(cmd))
            if a is None:
                a = checked[id(cmd)] = self._command_args(cmd)
            args.append(a)
        table = np.array(args, dtype=float).reshape(n, 5)
        kind = np.ascontiguousarray(table[:, 0], dtype=np.int64)
        mode = np.ascontiguousarray(table[:, 1], dtype=np.int64)
        setpoint, vel_limit, force_limit = (np.ascontiguousarray(table[:, i]) for i in (2, 3, 4))
        pending = self.pending
        span_s = float(t_end.max()) - self.t_s if n else 0.0
        cap = len(pending) + int(max(span_s, 0.0) * self.P[P_SRATE]) + n + 8
        PE, PS, PI = np.empty(cap), np.empty((cap, 2)), np.empty((cap, 2), dtype=np.int64)
        for i, (emit_s, smp) in enumerate(pending):
            PE[i], PS[i, 0], PS[i, 1], PI[i, 0], PI[i, 1] = emit_s, smp.t_s, smp.force_n, smp.seq, int(smp.flags)
        X = np.array([self.drive_report[0], self.drive_report[1], contact_s])
        RP, RS, RI = np.empty((n, N_R)), np.empty((cap, N_S)), np.empty((cap, 2), dtype=np.int64)
        done, n_out, n_left, last_accepted, err = batch(
            t_end, kind, mode, setpoint, vel_limit, force_limit, float(reach_x), float(stop_t), float(armed_s),
            float(post_s), float(self._ticks_per_s), float(self._latency_s), self._chunk, X, PE, PS, PI,
            len(pending), self.F, self.I, self.P, self.Q, self.G, self.FL, self.W, self.B, self.SG, self.OF, self.OI,
            RP, RS, RI)
        self._tick = int(self.I[I_TICK])
        if last_accepted >= 0:
            self._accepted(commands[last_accepted])
        self.pending = deque((e, ForceSample(t, v, q, self._flag(b)))
                             for e, (t, v), (q, b) in zip(PE[:n_left].tolist(), PS[:n_left].tolist(),
                                                          PI[:n_left].tolist()))
        self.drive_report = (float(X[X_POS]), float(X[X_VEL]))
        if err:
            raise ValueError(f"run_periods: period {done} is longer than {self._chunk} servo ticks")
        RP, RS, RI = RP[:done], RS[:n_out], RI[:n_out]
        return PeriodRun(RP[:, R_T].copy(), RP[:, R_XMEAS].copy(), RP[:, R_XREF].copy(), RP[:, R_VREF].copy(),
                         RP[:, R_ONSET].copy(), RS[:, S_T].copy(), RS[:, S_VAL].copy(), RI[:, 0].copy(),
                         RI[:, 1].copy(), RS[:, S_POS].copy(), RS[:, S_VEL].copy(), float(X[X_CONTACT]))

    def _flag(self, bits: int) -> SensorFlag:
        fl = self._flags.get(bits)
        if fl is None:
            fl = self._flags[bits] = SensorFlag(bits)
        return fl

    @property
    def contact_onset_s(self) -> float:
        return float(self.F[F_TONSET])

    def truth(self) -> Any:
        """:func:`sim_plant.rig.rig_truth` of the current state."""
        F = self.F.tolist()  # one conversion: numpy scalar reads cost more than the list
        x, c_pos, f_c, f_ta = F[F_X], F[F_CPOS], F[F_FC], F[F_FTA]
        pos = c_pos if c_pos == c_pos else x
        tension = f_ta if f_ta == f_ta else F[F_FT]
        return self._truth_type(
            self._tick / self._ticks_per_s, pos, F[F_V], self._contact_pos_m - pos, f_c, tension,
            tension - f_c - self._payload_kg * F[F_ACC], f_c > 0.0, F[F_TCONTACT],
        )
