"""The simulated rig: tissue + contact + axis + sensor, stepped deterministically.

``rig_step(state, command, t_s, params)`` is the pure core: it advances the
physics to ``t_s`` and returns the telemetry the rig emits on the way, exactly
what the real rig sends (:class:`plant.interface.ForceSample`,
:class:`plant.interface.AxisState`). :class:`SimRig` is a thin stateful
wrapper.

Time base
---------
Physics advances in ticks of the drive's servo period (``AxisParams.servo_rate_hz``,
2 kHz by default); the state's time is always a whole number of ticks and a
call to a ``t_s`` between ticks stops at the last tick not after it. A new
command takes effect at the first tick of the call. Within a tick the motor
force is held (the drive's ZOH); the carriage mass is integrated by
symplectic Euler with Karnopp stick-slip friction, in
``AxisParams.contact_substeps`` sub-steps while the stiff contact is closed or
about to close; the viscoelastic states are advanced *exactly* for the
position ramp of each sub-step, and contact onset is located inside the
sub-step, so an ideal constant-speed run matches Eq. 2 and Eq. 5 to rounding.

Telemetry
---------
- ForceSample k is taken at ``k / sensor.rate_hz`` (sensor clock = sim clock),
  delivered ``sensor.latency_s`` later; a dropped sample is never delivered
  and the next one carries ``SensorFlag.GAP_BEFORE``.
- AxisState at ``axis.state_rate_hz`` (1 kHz default): encoder position, the
  drive's velocity estimate, motor force, mode and faults.

Disturbances
------------
``params.disturbances`` (:mod:`sim_plant.disturbances`) adds, each only when
enabled: the ball-screw transmission between the drive's encoder (``pos_m``)
and the carriage (``carriage_pos_m``, what tissue and contact see); tissue
stick-slip over the fixture edge (the tissue is then attached at
``wrap_m`` and the sensor reads ``tissue_sensor_force_n``); the frame mode and
the cable in the sensor force; the Nano-17's noise spectrum, per-gauge counts
and thermal drift in each sample. With every component off the arithmetic is
the ideal rig's, unchanged.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import fields
from typing import Any

import numpy as np
from numpy.typing import NDArray

from plant.interface import AxisCommand, AxisMode, AxisState, DriveFault, ForceSample, SensorFlag
from sim_plant import axis as ax
from sim_plant import disturbances as dm
from sim_plant import sensor as sn
from sim_plant.params import AxisParams, ContactParams, RigParams, SensorParams, TissueParams
from sim_plant.rig_model import PeriodRun, RigReadout, RigState, RigTruth, step_plan
from sim_plant.tissue import make_specimen, step_coefficients

__all__ = [
    "AxisParams", "ContactParams", "RigParams", "SensorParams", "SimRig",
    "TissueParams", "rig_initial_state", "rig_step",
]

_EPS_T = 1e-9


def rig_initial_state(params: RigParams, seed: int = 0, start_pos_m: float | None = None) -> RigState:
    """The rig at rest at ``start_pos_m`` (default: at contact, gap 0), drive DISABLED.

    The tissue strips are drawn from ``seed`` and rest at their initial tension.
    """
    from teleop.core.errors import ConfigError

    seed = int(seed)
    if seed < 0:  # numpy's SeedSequence takes only non-negative integers
        raise ConfigError(f"seed = {seed}: must be a non-negative integer")
    pos = params.contact.contact_pos_m if start_pos_m is None else float(start_pos_m)
    if not params.axis.travel_min_m <= pos <= params.axis.travel_max_m:
        raise ConfigError(f"start_pos_m = {pos:g} m: outside the axis travel")
    spec = make_specimen(params.tissue, seed, start_pos_m=pos)
    res = params.axis.encoder_resolution_m
    x_meas = round(pos / res) * res if res > 0 else pos
    ft = sum(ks * (e - pos - s) for ks, e, s in zip(spec.k_series, spec.e_offset, spec.s0))
    dist = params.disturbances
    extra: dict[str, Any] = {"slow_force_n": (0.0,) * spec.n} if spec.k_slow else {}
    if dist.any_enabled:
        from sim_plant import disturbances as dm

        half = 0.5 * dist.lead_screw.backlash_m if dist.lead_screw.enabled else 0.0
        # the carriage lies on the flank the tissue tension presses it to (or, under the guide
        # friction, where the last move left it: assume the pull side)
        offset = half if ft > params.axis.static_friction_n else -half
        # homing puts the carriage at the start position: the transmission error counts from there
        zero = offset + (dm.transmission_error_m(dist.lead_screw, dm.screw_phases(seed), pos)
                         if dist.lead_screw.enabled else 0.0)
        carriage = pos
        extra.update(carriage_pos_m=carriage, backlash_offset_m=offset, cable_origin_m=carriage,
                     transmission_zero_m=zero)
        if dist.stick_slip.enabled:
            extra.update(wrap_m=carriage, tissue_sensor_force_n=ft,
                         stick_mu=dm.stick_threshold_mu(dist.stick_slip, seed, 0))
        if dist.sensor_noise.enabled:
            extra["flicker"] = dm.flicker_initial(dist.sensor_noise, seed)
    return RigState(
        tick=0, seed=seed, specimen=spec, pos_m=pos, vel_mps=0.0, accel_mps2=0.0, strip_s=spec.s0,
        contact_d=0.0, tissue_force_n=ft, contact_force_n=0.0, contact_time_s=math.nan, contact_onset_s=math.nan,
        mode=AxisMode.DISABLED, setpoint=0.0, vel_limit_mps=0.0, force_limit_n=0.0,
        last_command_s=-math.inf, last_command_seq=-1, faults=DriveFault.NONE, holding=False,
        x_ref=x_meas, v_ref=0.0, integ=0.0, x_meas=x_meas, v_est=0.0, motor_force_n=0.0,
        sensor_bias_n=sn.sensor_bias_n(params.sensor, seed), sensor_drift_n=0.0, next_sample=0,
        sample_seq=0, gap_pending=False, pending=(), next_state_report=0, **extra,
    )


_FIELDS = tuple(f.name for f in fields(RigState))


def _replace(state: RigState, changes: dict[str, Any]) -> RigState:
    """``dataclasses.replace`` without its per-call introspection (hot path)."""
    return RigState(*[changes[n] if n in changes else getattr(state, n) for n in _FIELDS])


def _accept(state: RigState, cmd: AxisCommand, t_s: float, params: RigParams) -> dict[str, Any]:
    """The drive's reaction to a received command, as changed state fields."""
    reason = ax.check_command(cmd, params.axis)
    if reason is not None:
        return {"faults": state.faults | DriveFault.COMMAND_REFUSED}
    faults = state.faults & ~(DriveFault.COMMAND_REFUSED | DriveFault.COMMAND_TIMEOUT)
    mode = AxisMode(cmd.mode)
    x_ref, v_ref, integ = state.x_ref, state.v_ref, state.integ
    if faults & DriveFault.FOLLOWING_ERROR:
        if mode == AxisMode.DISABLED:  # disabling resets a latched following error (fault reset)
            faults &= ~DriveFault.FOLLOWING_ERROR
        else:
            return {"faults": faults | DriveFault.COMMAND_REFUSED}
    if state.mode == AxisMode.DISABLED and mode != AxisMode.DISABLED:
        # bumpless enable: start the reference where the axis is
        x_ref, v_ref, integ = state.x_meas, 0.0, 0.0
    return {"mode": mode, "setpoint": float(cmd.setpoint), "vel_limit_mps": float(cmd.vel_limit_mps),
            "force_limit_n": float(cmd.force_limit_n), "last_command_s": t_s, "last_command_seq": cmd.seq,
            "faults": faults, "holding": False, "x_ref": x_ref, "v_ref": v_ref, "integ": integ}


def rig_step(state: RigState, command: AxisCommand | None, t_s: float, params: RigParams
             ) -> tuple[RigState, list[ForceSample | AxisState]]:
    """Advance the rig to ``t_s`` (s) and return its telemetry up to then.

    Parameters
    ----------
    state : RigState
    command : AxisCommand or None
        A newly received command (applied from the current tick), or None to
        keep executing the last valid one. Refused commands set
        ``DriveFault.COMMAND_REFUSED`` and change nothing else.
    t_s : float
        Target time (s, sim clock); earlier than the state's time: no-op.
    params : RigParams

    Returns
    -------
    (RigState, list)
        The new state and the ForceSample / AxisState values emitted in
        ``(previous t, t_s]``, in time order.
    """
    ap, sp, cp = params.axis, params.sensor, params.contact
    period = 1.0 / ap.servo_rate_hz
    t_now = state.tick * period
    changes = _accept(state, command, t_now, params) if command is not None else None
    n_ticks = int(math.floor((t_s - t_now) / period + 1e-7))
    out: list[ForceSample | AxisState] = []
    if n_ticks <= 0:
        return _deliver(_replace(state, changes) if changes else state, t_s, out)
    return _run(state, n_ticks, t_s, params, out, changes)


def _deliver(state: RigState, t_s: float, out: list) -> tuple[RigState, list]:
    if state.pending and state.pending[0][0] <= t_s + _EPS_T:
        keep = []
        for emit, s in state.pending:
            if emit <= t_s + _EPS_T:
                out.append(s)
            else:
                keep.append((emit, s))
        state = _replace(state, {"pending": tuple(keep)})
    return state, out


def _run(state: RigState, n_ticks: int, t_end: float, params: RigParams, out: list,
         changes: dict[str, Any] | None = None) -> tuple[RigState, list]:
    ap, sp, cp = params.axis, params.sensor, params.contact
    spec = state.specimen
    plan = step_plan(params, spec)
    period = plan.period
    seed = state.seed
    n_sub_contact = ap.contact_substeps
    mass = ap.mass_kg
    m_payload = ap.payload_mass_kg
    gains = plan.gains
    res = ap.encoder_resolution_m
    alpha = plan.alpha
    b_visc = ap.viscous_n_s_per_m
    timeout = ap.command_timeout_s
    kinematic = ap.kinematic
    h_sub = plan.h_sub
    members = plan.members
    g_ks, g_off, g_full, g_sub = plan.g_ks, plan.g_off, plan.g_full, plan.g_sub
    n_groups = len(members)
    ke, kk_c, eta_c, xc = cp.k_elastic_n_per_m, cp.k_kelvin_n_per_m, cp.eta_n_s_per_m, cp.contact_pos_m
    cc_full, cc_sub = plan.cc_full, plan.cc_sub
    decay_full, decay_sub = plan.decay_full, plan.decay_sub
    sensor_rate = sp.rate_hz
    state_rate = ap.state_rate_hz
    s_all = state.strip_s

    # unpack the state (with the accepted command's changes) into locals: the loop is the hot path
    if changes:
        state = _replace(state, changes)
    tick = state.tick
    x, v, acc = state.pos_m, state.vel_mps, state.accel_mps2
    s_list = [s_all[m[0]] for m in members]
    g_kslow = plan.g_kslow
    slow_on = bool(g_kslow)
    sl_list = [sum(state.slow_force_n[i] for i in m) for m in members] if slow_on else []
    tau_slow = spec.tau_slow_s
    d_c = state.contact_d
    f_t, f_c = state.tissue_force_n, state.contact_force_n
    t_contact = state.contact_time_s
    t_onset = state.contact_onset_s
    mode_enum = state.mode
    mode = int(mode_enum)
    DISABLED, VELOCITY = int(AxisMode.DISABLED), int(AxisMode.VELOCITY)
    F_TIMEOUT, F_LIMIT, F_FORCE, F_FOLLOW = (int(DriveFault.COMMAND_TIMEOUT), int(DriveFault.POSITION_LIMIT),
                                             int(DriveFault.FORCE_LIMIT), int(DriveFault.FOLLOWING_ERROR))
    GAP_BEFORE = SensorFlag.GAP_BEFORE
    setpoint, vel_limit, force_limit = state.setpoint, state.vel_limit_mps, state.force_limit_n
    last_cmd = state.last_command_s
    faults = int(state.faults)
    holding = state.holding
    x_ref, v_ref, integ = state.x_ref, state.v_ref, state.integ
    x_meas, v_est, f_m = state.x_meas, state.v_est, state.motor_force_n
    drift = state.sensor_drift_n
    bias = state.sensor_bias_n
    k_sample = state.next_sample
    seq = state.sample_seq
    gap = state.gap_pending
    pending = list(state.pending)
    k_report = state.next_state_report
    f_sensor_prev = f_t - f_c - m_payload * acc
    lp = sp.lowpass_hz > 0.0
    lp_gain = -math.expm1(-2.0 * math.pi * sp.lowpass_hz * period) if lp else 1.0
    f_filt = state.sensor_filter_n
    if lp:
        if f_filt != f_filt:  # NaN: start settled
            f_filt = f_sensor_prev
        f_sensor_prev = f_filt
    # --- disturbances (sim_plant.disturbances); each inert when off
    dist = params.disturbances
    ls, ss, sno, tdr, fvb = dist.lead_screw, dist.stick_slip, dist.sensor_noise, dist.thermal, dist.vibration
    ls_on, ss_on, noise_on, thermal_on, vib_on = ls.enabled, ss.enabled, sno.enabled, tdr.enabled, fvb.enabled
    c_pos = state.carriage_pos_m if state.carriage_pos_m == state.carriage_pos_m else x
    b_off = state.backlash_offset_m
    t_zero = state.transmission_zero_m
    phases = dm.screw_phases(seed) if ls_on else (0.0, 0.0)
    # the nut's true position (encoder position + lead/step error): the play acts on it
    nut = x + dm.transmission_error_m(ls, phases, x) if ls_on else x
    w_pos = state.wrap_m if ss_on else c_pos
    f_ta = state.tissue_sensor_force_n if ss_on else f_t
    stick_event, stick_mu = state.stick_event, state.stick_mu
    k_wrap = ss.segment_stiffness_ratio * sum(g_ks) if ss_on else 0.0
    flick = state.flicker
    flick_coef = dm.flicker_coefficients(sno, sensor_rate) if noise_on else ()
    fr_y, fr_v = state.frame_y_m, state.frame_v_mps
    fr_a = 0.0
    if vib_on:
        (fa00, fa01, fa10, fa11), (fb0, fb1) = plan.frame_ad, plan.frame_bd
        fr_a = dm.frame_acceleration(fvb, fr_y, fr_v, -state.motor_force_n)
    k_cable = fvb.cable_stiffness_n_per_m if vib_on else 0.0
    cable0 = state.cable_origin_m
    margin = (ls.backlash_m + 2.0 * (ls.periodic_error_m + ls.step_error_m)) if ls_on else 0.0
    if dist.any_enabled:
        f_sensor_prev = f_ta - f_c - m_payload * (acc + fr_a) - k_cable * (c_pos - cable0)
        if lp:
            f_sensor_prev = f_filt
    fe_limit = ap.following_error_limit_m
    f_lim = min(force_limit, ap.motor_force_limit_n)
    fault_enums: dict[int, DriveFault] = {}
    acc_lim = ap.accel_limit_mps2
    cruise_d = 0.0 if math.isinf(acc_lim) else (vel_limit + 0.5 * acc_lim * period) ** 2 / (2.0 * acc_lim)
    next_ts = k_sample / sensor_rate
    next_tr = k_report / state_rate

    for _ in range(n_ticks):
        t0 = tick * period
        t1 = t0 + period
        # --- drive: watchdog, reference, servo law (computed at t0, held over the tick)
        if mode != DISABLED and not holding and t0 - last_cmd > timeout + _EPS_T:
            holding = True
            faults |= F_TIMEOUT
        faults &= ~(F_LIMIT | F_FORCE)
        if mode == DISABLED:
            x_ref, v_ref, integ, f_m = x_meas, 0.0, 0.0, 0.0
        else:
            v_ref_prev = v_ref
            if holding:
                x_ref, v_ref = ax.stop_profile_step(x_ref, v_ref, ap, period)
            elif mode == VELOCITY:
                target = max(-vel_limit, min(vel_limit, setpoint))
                x_ref, v_ref, at_lim = ax.velocity_profile_step(x_ref, v_ref, target, ap, period)
                if at_lim:
                    faults |= F_LIMIT
            else:
                d = setpoint - x_ref
                if ((v_ref == vel_limit and d > 0.0) or (v_ref == -vel_limit and d < 0.0)) and abs(d) >= cruise_d:
                    x_ref += v_ref * period  # cruising (what position_profile_step would do, faster)
                else:
                    x_ref, v_ref = ax.position_profile_step(x_ref, v_ref, setpoint, vel_limit, ap, period)
            if not kinematic and abs(x_ref - x_meas) > fe_limit:
                faults |= F_FOLLOW
                holding = True
                x_ref, v_ref = x_meas, v_est
            if kinematic:
                f_m = 0.0
            else:
                f_m, integ, sat = ax.servo_force(x_ref, v_ref, x_meas, v_est, integ, gains, f_lim, period,
                                                 mass * (v_ref - v_ref_prev) / period)
                if sat:
                    faults |= F_FORCE
        # --- mechanics over the tick
        near = f_c > 0.0 or d_c > 0.0 or (xc - c_pos) < abs(v) * 2.0 * period + 1e-6 + margin
        if kinematic:
            near = near or (xc - x) < abs(x_ref - x) * 2.0 + 1e-9
        n_sub = n_sub_contact if near else 1
        h = h_sub if near else period
        coefs = g_sub if near else g_full
        cc = cc_sub if near else cc_full
        decay = decay_sub if near else decay_full
        x_start = x
        disabled = mode == DISABLED
        f_static = ap.static_friction_n + (ap.brake_force_n if disabled else 0.0)
        f_coul = ap.coulomb_n + (ap.brake_force_n if disabled else 0.0)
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
            # carriage (fragment) position: nut + transmission error + play
            cp0 = c_pos
            if ls_on:
                nut1 = x1 + dm.transmission_error_m(ls, phases, x1)
                held = b_off - (nut1 - nut)
                b_off = dm.backlash_offset(ls, b_off, nut1 - nut, f_ta - f_c, f_static, ke if f_c > 0.0 else 0.0,
                                           k_wrap + sum(g_ks))
                nut = nut1
                # held by friction inside the play: the carriage stays exactly where it is (no rounding creep)
                cp1 = cp0 if b_off == held else nut1 + b_off - t_zero
            else:
                cp1 = x1
            # tissue: exact for the ramp of its attachment, w0 -> w1 (the carriage, or the strip at the edge)
            wp0 = w_pos
            wp1 = wp0 if ss_on else cp1
            ft_new = 0.0
            s_trial = s_list[:] if ss_on else s_list
            dx = wp0 - wp1  # = e1 − e0
            k_taut = 0.0
            for i in range(n_groups):
                e0 = g_off[i] - wp0
                phi, c0, c1 = coefs[i]
                si = phi * s_trial[i] + c0 * e0 + c1 * dx
                s_trial[i] = si
                fi = g_ks[i] * (e0 + dx - si)
                if fi > 0.0:
                    ft_new += fi
                    k_taut += g_ks[i] * (1.0 - c1)
            if slow_on:  # long-term relaxation arms, exact for the ramp
                sdec = plan.slow_decay_sub if near else plan.slow_decay_full
                sgain = tau_slow * (1.0 - sdec) / h
                ft_new += sum(fs * sdec + kg * dx * sgain for fs, kg in zip(sl_list, g_kslow))
            if ss_on:
                # stick trial: the edge holds the strip; the fragment-side segment takes the motion
                fa_new = f_ta - k_wrap * (cp1 - cp0)
                diff = ft_new - fa_new
                if abs(diff) > stick_mu * ss.wrap_angle_rad * ft_new:
                    # slip: the massless slider moves until the difference has dropped (undamped overshoot)
                    sgn = 1.0 if diff > 0.0 else -1.0
                    target = dm.slip_target_difference(ss, ft_new, sgn, stick_mu)
                    dw = (diff - target) / (k_wrap + k_taut)
                    wp1 = wp0 + dw
                    stick_event += 1
                    stick_mu = dm.stick_threshold_mu(ss, seed, stick_event)
                    ft_new = 0.0
                    dx = wp0 - wp1
                    for i in range(n_groups):
                        e0 = g_off[i] - wp0
                        phi, c0, c1 = coefs[i]
                        si = phi * s_list[i] + c0 * e0 + c1 * dx
                        s_list[i] = si
                        fi = g_ks[i] * (e0 + dx - si)
                        if fi > 0.0:
                            ft_new += fi
                    if slow_on:
                        ft_new += sum(fs * sdec + kg * dx * sgain for fs, kg in zip(sl_list, g_kslow))
                    fa_new += k_wrap * dw
                else:
                    s_list[:] = s_trial
                w_pos = wp1
                f_ta = fa_new if fa_new > 0.0 else 0.0
            else:
                w_pos = cp1
                f_ta = ft_new
            if slow_on:
                sl_list = [fs * sdec + kg * dx * sgain for fs, kg in zip(sl_list, g_kslow)]
            c_pos = cp1
            # contact: unilateral three-element chain, onset located in the sub-step
            p0 = cp0 - xc
            p1 = cp1 - xc
            if d_c == 0.0 and p0 <= 0.0 and p1 <= 0.0:  # open and fully recovered: nothing to do
                x, v, acc, f_t, f_c = x1, v1, a1, ft_new, 0.0
                continue
            q0 = (p0 if p0 > 0.0 else 0.0) - d_c
            if q0 > 0.0 or (f_c > 0.0 and p1 > d_c):
                phi, c0, c1 = cc
                d_c = phi * d_c + c0 * p0 + c1 * (p1 - p0)
            elif p1 > d_c:
                # gap closes inside the sub-step at fraction r (x linear in the sub-step)
                r = (d_c - p0) / (p1 - p0) if p1 != p0 else 0.0
                r = min(max(r, 0.0), 1.0)
                if r > 0.0:
                    d_c *= math.exp(-kk_c / eta_c * h * r)
                hr = h * (1.0 - r)
                if hr > 0.0:
                    pr = p0 + (p1 - p0) * r
                    phi, c0, c1 = step_coefficients(ke, kk_c, eta_c, hr)
                    d_c = phi * d_c + c0 * pr + c1 * (p1 - pr)
                t_onset = t0 + (j + r) * h
                if t_contact != t_contact:  # NaN: first contact
                    t_contact = t_onset
            elif d_c > 0.0:
                d_c *= decay
                if d_c < 1e-15:  # fully recovered: stop sub-stepping
                    d_c = 0.0
            q1 = (p1 if p1 > 0.0 else 0.0) - d_c
            fc_new = ke * q1 if q1 > 0.0 else 0.0
            x, v, acc, f_t, f_c = x1, v1, a1, ft_new, fc_new
        # --- encoder and the drive's velocity estimate
        xm_new = round(x / res) * res if res > 0.0 else x
        if kinematic:
            v_est = v
        else:
            v_est = alpha * v_est + (1.0 - alpha) * (xm_new - x_meas) / period
        x_meas = xm_new
        tick += 1
        # --- frame mode, driven by the reaction of the motor force (held over the tick)
        if vib_on:
            fr_y, fr_v = fa00 * fr_y + fa01 * fr_v + fb0 * -f_m, fa10 * fr_y + fa11 * fr_v + fb1 * -f_m
            fr_a = dm.frame_acceleration(fvb, fr_y, fr_v, -f_m)
        # --- sensor samples in (t0, t1]
        if dist.any_enabled:
            f_sensor = f_ta - f_c - m_payload * (acc + fr_a) - k_cable * (c_pos - cable0)
        else:
            f_sensor = f_t - f_c - m_payload * acc
        if lp:  # first-order anti-aliasing filter of the sensor electronics, exact for a held input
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
                    drift += sn.drift_increment_n(sp, seed, k_sample)
                if sn.dropped(sp, seed, k_sample):
                    gap = True
                else:
                    if thermal_on:
                        ftrue += dm.thermal_drift_n(tdr, ts)
                    if noise_on:
                        flick, f_flicker = dm.flicker_step(flick_coef, flick, seed, k_sample)
                        ftrue = dm.gauge_reading_n(sno, seed, k_sample, ftrue + bias + drift + f_flicker) - bias - drift
                    val, flags = sn.measure(sp, seed, k_sample, ftrue, bias, drift)
                    if gap:
                        flags |= GAP_BEFORE
                        gap = False
                    pending.append((ts + sp.latency_s, ForceSample(ts, val, seq, flags)))
                    seq += 1
            k_sample += 1
            next_ts = k_sample / sensor_rate
        f_sensor_prev = f_sensor
        # --- drive telemetry
        while next_tr <= t1 + _EPS_T:
            fe = fault_enums.get(faults)
            if fe is None:
                fe = fault_enums[faults] = DriveFault(faults)
            out.append((next_tr, AxisState(next_tr, x_meas, v_est, f_m, mode_enum, fe)))
            k_report += 1
            next_tr = k_report / state_rate
        while pending and pending[0][0] <= t1 + _EPS_T:
            out.append(pending.pop(0))

    fe = fault_enums.get(faults)
    new = RigState(
        tick, seed, spec, x, v, acc, tuple(s_list[gi] for gi in plan.group_index), d_c, f_t, f_c, t_contact, t_onset,
        mode_enum, setpoint, vel_limit, force_limit, last_cmd, state.last_command_seq,
        fe if fe is not None else DriveFault(faults), holding, x_ref, v_ref, integ, x_meas, v_est, f_m,
        bias, drift, k_sample, seq, gap, tuple(pending), k_report, tick * period, f_filt if lp else math.nan,
        c_pos if dist.any_enabled else math.nan, b_off, w_pos if ss_on else math.nan,
        f_ta if ss_on else math.nan, stick_event, stick_mu, flick, fr_y, fr_v, cable0, t_zero,
        tuple(sl_list[gi] * spec.k_slow[i] / g_kslow[gi] for i, gi in enumerate(plan.group_index)) if slow_on
        else state.slow_force_n,
    )
    out.sort(key=lambda item: item[0])
    return _deliver(new, t_end, [item[1] for item in out])


def rig_truth(state: RigState, params: RigParams) -> RigTruth:
    """Ground truth of a state."""
    pos = state.carriage_pos_m if state.carriage_pos_m == state.carriage_pos_m else state.pos_m
    gap = params.contact.contact_pos_m - pos
    tension = state.tissue_sensor_force_n if state.tissue_sensor_force_n == state.tissue_sensor_force_n \
        else state.tissue_force_n
    return RigTruth(
        t_s=state.tick / params.axis.servo_rate_hz, pos_m=pos, vel_mps=state.vel_mps, contact_gap_m=gap,
        contact_force_n=state.contact_force_n, tissue_force_n=tension,
        sensor_force_n=tension - state.contact_force_n - params.axis.payload_mass_kg * state.accel_mps2,
        in_contact=state.contact_force_n > 0.0, contact_time_s=state.contact_time_s,
    )


class SimRig:
    """Stateful wrapper over :func:`rig_step` (filterpy style).

    With numba installed it can step the compiled kernel of
    :mod:`sim_plant.rig_kernel` over state kept in arrays (equal to the
    reference to 1e-12, tests/sim_plant/test_rig_kernel.py): ``fast=True``
    whenever numba is there, ``fast=False`` never (:func:`rig_step` itself),
    ``None`` (default) as :func:`sim_plant.rig_kernel.auto_compiled` decides
    (``FRACTURE_TELEOP_JIT``; by default once the process has simulated
    enough to win the kernel's load time back — the switch is exact).
    ``state`` is the :class:`RigState` either way (built when read, then
    reused until the next :meth:`advance`).

    Examples
    --------
    >>> rig = SimRig(RigParams(), seed=0)
    >>> out = rig.advance(0.5)       # 0.5 s of a DISABLED drive: telemetry only
    """

    def __init__(self, params: RigParams | None = None, seed: int = 0, start_pos_m: float | None = None,
                 fast: bool | None = None) -> None:
        self.params = params if params is not None else RigParams()
        self.seed = seed
        self.start_pos_m = start_pos_m
        self._fast = fast
        self._engine: Any = None
        self._state: RigState | None = None
        self._drive_report = (math.nan, math.nan)
        self.state = rig_initial_state(self.params, self.seed, self.start_pos_m)

    def __repr__(self) -> str:
        return (f"SimRig(seed={self.seed}, t_s={self.t_s:g}, "
                f"{'compiled' if self._engine is not None else 'reference'})")

    @property
    def compiled(self) -> bool:
        """True when the compiled kernel steps this rig."""
        return self._engine is not None

    @property
    def state(self) -> RigState:
        if self._state is None:
            self._state = self._engine.to_state()
        return self._state

    @state.setter
    def state(self, value: RigState) -> None:
        self._state = value
        from sim_plant import rig_kernel

        use = (self._fast is True and rig_kernel.available()) or (self._fast is None and rig_kernel.auto_compiled())
        self._drive_report = self.drive_report  # not part of the state: it stays with the rig
        if use and 0 <= value.seed < 1 << 63:  # the kernel's counters are 64-bit
            if self._engine is not None and self._engine.specimen is value.specimen and self._engine.seed == value.seed:
                self._engine.load(value)
            else:
                self._engine = rig_kernel.RigEngine(value, self.params)
            self._engine.drive_report = self._drive_report
        else:
            self._engine = None

    @property
    def t_s(self) -> float:
        if self._engine is not None:
            return self._engine.tick / self.params.axis.servo_rate_hz
        return self.state.tick / self.params.axis.servo_rate_hz

    def advance(self, t_s: float, command: AxisCommand | None = None, axis_states: bool = True
                ) -> list[ForceSample | AxisState]:
        """Apply ``command`` (if any) now and run to ``t_s``; returns the telemetry emitted.

        ``axis_states=False``: the force samples only (a caller that keeps
        nothing else saves building the drive's 1 kHz reports).
        """
        if self._engine is not None:
            self._state = None
            return self._engine.advance(command, t_s, axis_states)
        before = self.state.tick
        self._state, out = rig_step(self.state, command, t_s, self.params)
        for o in reversed(out):
            if isinstance(o, AxisState):
                self._drive_report = (o.pos_m, o.vel_mps)
                break
        if self._fast is None:
            from sim_plant import rig_kernel

            rig_kernel.note_reference_ticks(self._state.tick - before)
            if rig_kernel.auto_compiled():  # this process has simulated enough to win the kernel's load back
                self.state = self._state
        return out if axis_states else [o for o in out if isinstance(o, ForceSample)]

    def advance_samples(self, t_s: float, command: AxisCommand | None = None
                        ) -> list[tuple[ForceSample, float, float]]:
        """:meth:`advance` keeping the force samples, each with the drive's latest report before it.

        Each item is ``(sample, pos_m, vel_mps)``: the sample and the position and velocity of the
        last AxisState delivered before it (in this call or an earlier one; NaN before the first),
        what a slave steps its detector with. The compiled path builds no AxisState for this;
        equal to filtering :meth:`advance`'s list (tests/sim_plant/test_rig_kernel.py).
        """
        if self._engine is not None:
            self._state = None
            return self._engine.advance_samples(command, t_s)
        pos, vel = self._drive_report
        out = []
        for o in self.advance(t_s, command):
            if isinstance(o, AxisState):
                pos, vel = o.pos_m, o.vel_mps
            else:
                out.append((o, pos, vel))
        return out

    def run_periods(self, t_end_s: Sequence[float] | NDArray[np.float64],
                    commands: Sequence[AxisCommand | None], *, reach_setpoint_m: float = math.nan,
                    stop_at_s: float = math.inf, contact_after_s: float = -math.inf,
                    post_contact_s: float = math.inf, contact_s: float = math.nan) -> PeriodRun:
        """Many command periods at once: ``advance_samples(t_end_s[k], commands[k])`` for each ``k``.

        What a commander's loop over :meth:`advance_samples` gets, in one call (the compiled
        path crosses into machine code once, not once a period; a command object repeated in
        ``commands`` is checked once). After each period the run notes the contact (the first
        ``contact_onset_s`` at or after ``contact_after_s``; ``contact_s`` is one seen before)
        and stops early after the first period at whose end ``x_ref == reach_setpoint_m`` with
        ``v_ref == 0`` (a position move arrived), or the state's time ``>= stop_at_s``, or
        ``t_s >= contact + post_contact_s``. Equal to that loop on either path, sample for
        sample (tests/sim_plant/test_rig_periods.py).
        """
        if len(commands) != len(t_end_s):
            raise ValueError(f"run_periods: {len(commands)} commands for {len(t_end_s)} periods")
        if self._engine is not None:
            self._state = None
            return self._engine.run_periods(t_end_s, commands, reach_setpoint_m, stop_at_s, contact_after_s,
                                            post_contact_s, contact_s)
        per: list[tuple[float, float, float, float, float]] = []
        smp: list[tuple[float, float, int, int, float, float]] = []
        contact = contact_s
        for k, (t_end, cmd) in enumerate(zip(t_end_s, commands)):
            for s, pos, vel in self.advance_samples(float(t_end), cmd):
                smp.append((s.t_s, s.force_n, s.seq, int(s.flags), pos, vel))
            st = self.readout()  # the state itself, or the kernel's readout once auto mode switched
            per.append((st.t_s, st.x_meas, st.x_ref, st.v_ref, st.contact_onset_s))
            onset = st.contact_onset_s
            if contact != contact and onset == onset and onset >= contact_after_s:
                contact = onset
            if self._stop_after(st, reach_setpoint_m, stop_at_s, contact, post_contact_s):
                break
            if self.compiled:  # auto mode switched to the kernel: the rest of the run is compiled
                tail = self.run_periods(t_end_s[k + 1:], commands[k + 1:], reach_setpoint_m=reach_setpoint_m,
                                        stop_at_s=stop_at_s, contact_after_s=contact_after_s,
                                        post_contact_s=post_contact_s, contact_s=contact)
                return _join_runs(per, smp, tail)
        return _join_runs(per, smp, None, contact)

    def _stop_after(self, st: RigState | RigReadout, reach_m: float, stop_at_s: float, contact: float,
                    post_s: float) -> bool:
        return ((st.x_ref == reach_m and st.v_ref == 0.0) or st.t_s >= stop_at_s
                or (contact == contact and self.t_s >= contact + post_s))

    def readout(self) -> RigState | RigReadout:
        """The fields a commander reads each period (:class:`RigReadout`), or the state itself.

        The compiled path builds no :class:`RigState` for it (``experiments.simulate`` asks every
        command period); the reference path has the state at hand.
        """
        if self._engine is not None:
            return self._engine.readout(self)
        return self.state

    @property
    def drive_report(self) -> tuple[float, float]:
        """(pos_m, vel_mps) of the drive's latest AxisState so far (NaN, NaN before the first)."""
        if self._engine is not None:
            return self._engine.drive_report
        return self._drive_report

    @property
    def contact_onset_s(self) -> float:
        """The state's ``contact_onset_s`` (read without building the whole state)."""
        if self._engine is not None:
            return float(self._engine.contact_onset_s)
        return self.state.contact_onset_s

    @property
    def truth(self) -> RigTruth:
        if self._engine is not None:
            return self._engine.truth()
        return rig_truth(self.state, self.params)


def _join_runs(per: list[tuple[float, float, float, float, float]],
               smp: list[tuple[float, float, int, int, float, float]], tail: PeriodRun | None,
               contact_s: float = math.nan) -> PeriodRun:
    """A :class:`PeriodRun` of the rows stepped one by one, followed by ``tail`` (a compiled rest)."""
    P = np.array(per, dtype=float).reshape(-1, 5)
    S = np.array([r[:2] + r[4:] for r in smp], dtype=float).reshape(-1, 4)
    SI = np.array([r[2:4] for r in smp], dtype=np.int64).reshape(-1, 2)
    run = PeriodRun(P[:, 0], P[:, 1], P[:, 2], P[:, 3], P[:, 4], S[:, 0], S[:, 1], SI[:, 0], SI[:, 1], S[:, 2],
                    S[:, 3], contact_s)
    if tail is None:
        return run
    joined: dict[str, Any] = {f: np.concatenate((getattr(run, f), getattr(tail, f))) for f in _RUN_ARRAYS}
    return PeriodRun(**joined, contact_s=tail.contact_s)


_RUN_ARRAYS = ("t_s", "x_meas_m", "x_ref_m", "v_ref_mps", "contact_onset_s", "sample_t_s", "sample_force_n",
               "sample_seq", "sample_flags", "sample_pos_m", "sample_vel_mps")
