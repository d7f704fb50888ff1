"""Generated input sequences for the slave core, and a digest of everything it did (issue 14's equality test).

The slave core's per-period code was rewritten for speed; its behaviour must not
change by one bit. :func:`digest_world` drives a :class:`~teleop.slave.SlaveCore`
(and the invariant observer beside it) through a seeded, generated world — an
operator that presses, releases, pushes, acknowledges and resets; a master that
stalls, drops heartbeats or commands and restarts under another node id; a
kinematic axis on tissue with a bone ahead; a sensor that sends NaN, invalid,
saturated, repeated or reordered samples; a drive that reports faults or answers
with acknowledgements (``command_seq``); a slave clock that repeats a period —
and hashes, per period, the ``repr`` of the core's output (every message, floats
exactly) and of its observable state (state, cause, clears, awaiting, faults,
detail, setpoint, score, armed, clamp times), and at the end every invariant
violation. ``tests/teleop/data/slave_core_digests.json`` holds the digests the
core of main produced before the rewrite (``python -m tests.teleop.slave_traces``
writes them; only re-record for a deliberate behaviour change).
"""

from __future__ import annotations

import hashlib
import json
import math
import random
import sys
from collections import deque
from pathlib import Path
from typing import Any

from detection.contract import Detection, detection_of
from plant.interface import AxisMode, AxisState, DriveFault, ForceSample, Received, SensorFlag
from teleop.protocol.messages import Heartbeat, OperatorCommand
from teleop.slave import SlaveConfig, SlaveCore
from teleop.slave.config import LimitParams
from teleop.slave.invariants import SlaveObserver

DIGESTS = Path(__file__).parent / "data" / "slave_core_digests.json"

T = 0.001
#: (seed, periods, detector): the registry's default detector, a scripted one, none
WORLDS: tuple[tuple[int, int, str], ...] = tuple(
    [(s, 2500, "default") for s in range(6)] + [(100 + s, 2500, "scripted") for s in range(6)]
    + [(200 + s, 1500, "none") for s in range(2)] + [(300 + s, 2500, "stiffness-kalman") for s in range(2)]
)


class _ScriptedDetector:
    """Fires when the world says so; raises on request (the core's DETECTOR_ERROR path)."""

    needs_motion = False
    threshold = 10.0

    def __init__(self) -> None:
        self.n = 0
        self.fire_next = False
        self.raise_next = False

    def step(self, sample: ForceSample, axis: AxisState | None) -> Detection:
        if self.raise_next:
            self.raise_next = False
            raise RuntimeError("scripted failure")
        self.n += 1
        fire, self.fire_next = self.fire_next, False
        return detection_of(sample.t_s, 50.0 if fire else 1.0 + 0.01 * self.n, self.n >= 5, self.threshold)

    def score_curve(self, *args: Any, **kwargs: Any) -> Any:
        raise NotImplementedError

    def reset(self) -> None:
        self.n = 0


def digest_world(seed: int, periods: int, detector: str) -> str:
    """sha256 over every period's outputs and state of a core driven through world ``seed``."""
    rng = random.Random(seed)
    force_limit = rng.choice([30.0, 12.0, 20.0])
    cfg = SlaveConfig(limits=LimitParams(force_limit_n=force_limit, force_limit_hysteresis_n=2.0),
                      hold_mode=rng.choice(["position", "velocity"]))
    scripted = _ScriptedDetector() if detector == "scripted" else None
    if detector == "scripted":
        core = SlaveCore(cfg, detector=scripted)
    elif detector == "none":
        core = SlaveCore(cfg, detector=None)
    else:
        core = SlaveCore(cfg, detector=detector)
    observer = SlaveObserver(cfg, keep_records=False)
    h = hashlib.sha256()
    tension = rng.uniform(-0.2, 0.9) * force_limit
    contact_m = rng.uniform(0.001, 0.006)
    pos = 0.0
    deadman = False
    f_cmd = 0.0
    ack = reset_btn = False
    node = "master-1"
    cmd_seq = hb_seq = fseq = 0
    stall = hb_gap = cmd_gap = force_gap = axis_gap = drive_left = 0
    delay = 0
    drive_bits = DriveFault.NONE
    acks = rng.random() < 0.5  # the drive answers with command_seq (the rig protocol)
    cmd_queue: deque[tuple[int, OperatorCommand]] = deque()
    tel_queue: deque[tuple[int, Received]] = deque()
    last_cmd = None
    acked: int | None = None
    t_core = 0.0
    for k in range(1, periods + 1):
        t = k * T
        # -- events of this period
        r = rng.random()
        if r < 0.02:
            deadman = not deadman
        elif r < 0.05:
            f_cmd = rng.choice([0.0, 0.05, 2.0, 10.0, 25.0, -10.0, -25.0, rng.uniform(-25, 25)])
        elif r < 0.055:
            ack = True
        elif r < 0.06:
            ack = False
        elif r < 0.063:
            reset_btn = not reset_btn
        elif r < 0.065:
            stall = rng.randint(20, 150)
        elif r < 0.067:
            hb_gap = rng.randint(5, 120)
        elif r < 0.069:
            cmd_gap = rng.randint(5, 120)
        elif r < 0.071:
            force_gap = rng.randint(5, 120)
        elif r < 0.0715:
            axis_gap = rng.randint(5, 120)
        elif r < 0.0725:
            drive_bits = rng.choice([DriveFault.FORCE_LIMIT, DriveFault.POSITION_LIMIT, DriveFault.COMMAND_TIMEOUT,
                                     DriveFault.INTERNAL, DriveFault.ESTOP, DriveFault.FORCE_LIMIT | DriveFault.ESTOP])
            drive_left = rng.randint(1, 60)
        elif r < 0.076:
            delay = rng.choice([0, 0, 3, 30, 80])
        elif r < 0.0765:
            node = f"master-{rng.randint(1, 3)}"
            if rng.random() < 0.5:
                cmd_seq = hb_seq = 0
        elif r < 0.0775 and scripted is not None:
            scripted.fire_next = True
        elif r < 0.0778 and scripted is not None:
            scripted.raise_next = True
        bad = ""
        if core.state.name == "FAULT" and rng.random() < 0.01:
            deadman, reset_btn = False, True  # the operator asks to leave FAULT
        if rng.random() < 0.002:
            bad = rng.choice(["nan", "invalid", "saturated", "repeat", "reorder", "over", "axis_nan", "t_nan"])
        # -- the axis follows the last command
        vel = 0.0
        if last_cmd is not None:
            if last_cmd.mode == AxisMode.VELOCITY:
                vel = last_cmd.setpoint
            elif last_cmd.mode == AxisMode.POSITION:
                vel = max(-0.01, min(0.01, (last_cmd.setpoint - pos) / T))
            acked = last_cmd.seq
        pos += vel * T
        true_f = tension - 800.0 * pos - 20_000.0 * max(0.0, pos - contact_m)
        if bad == "over":
            true_f = -(force_limit + 3.0)
        if axis_gap == 0:
            bits = drive_bits if drive_left > 0 else DriveFault.NONE
            p = math.nan if bad == "axis_nan" else pos
            state = AxisState(t, p, vel, 0.0, last_cmd.mode if last_cmd is not None else AxisMode.DISABLED, bits,
                              command_seq=acked if acks else None)
            tel_queue.append((k + delay, Received(0.0, state)))
        if k % 10 == 0 and force_gap == 0:
            fseq += 1
            f, flags = true_f + rng.gauss(0.0, 0.003), SensorFlag.NONE
            ts = math.nan if bad == "t_nan" else t
            if bad == "nan":
                f = math.nan
            elif bad == "invalid":
                flags = SensorFlag.INVALID
            elif bad == "saturated":
                f, flags = math.copysign(35.0, f), SensorFlag.SATURATED
            seq = fseq - 1 if bad == "repeat" else fseq
            item = (k + 2 + delay, Received(0.0, ForceSample(ts, f, seq, flags)))
            if bad == "reorder" and tel_queue:
                tel_queue.insert(len(tel_queue) - 1, item)
            else:
                tel_queue.append(item)
        telemetry = []
        while tel_queue and tel_queue[0][0] <= k:
            telemetry.append(Received(t, tel_queue.popleft()[1].value))
        cmd = hb = None
        if stall == 0:
            if cmd_gap == 0:
                cmd_seq += 1
                fc = math.nan if bad == "nan" and rng.random() < 0.3 else (f_cmd if deadman else 0.0)
                cmd_queue.append((k, OperatorCommand(t, cmd_seq, fc, deadman, ack, reset=reset_btn)))
            if k % 10 == 0 and hb_gap == 0:
                hb_seq += 1
                hb = Heartbeat(t, hb_seq, node)
        while cmd_queue and cmd_queue[0][0] <= k:
            cmd = cmd_queue.popleft()[1]
        t_core = t_core if rng.random() < 0.0002 else t  # a repeated period now and then (CLOCK_ERROR)
        if rng.random() < 0.0005 and core.state.name in ("FAULT", "DISABLED"):
            h.update(repr(core.reset(t_core)).encode())
        out = core.step(t_core, cmd, hb, telemetry)
        observer.observe(t, cmd, hb, telemetry, core.state, core.cause, out.command, force_n=true_f, pos_m=pos)
        last_cmd = out.command
        h.update(repr(out).encode())
        h.update(repr((core.state, core.cause, core.clears, core.awaiting, core.active_faults, core.detail,
                       core.v_setpoint, core.score, core.armed, core.clamp_applied_t_s, core.force_n,
                       core.force_estimate_n, core.pos_m, core.tare_n)).encode())
        stall = max(0, stall - 1)
        hb_gap = max(0, hb_gap - 1)
        cmd_gap = max(0, cmd_gap - 1)
        force_gap = max(0, force_gap - 1)
        axis_gap = max(0, axis_gap - 1)
        drive_left = max(0, drive_left - 1)
    h.update(repr((core.clamp_times, core.detections, sorted(core.latched), sorted(core.faults))).encode())
    h.update(repr(observer.violations).encode())
    return h.hexdigest()


#: lockstep sessions (slave core, observer, operator and rig together): (name, SessionSpec keyword arguments)
SESSIONS: tuple[tuple[str, dict[str, Any]], ...] = (
    ("4.5 hurried", {"experiment": "4.5", "operator": "hurried", "seed": 3}),
    ("2.1 heartbeat loss", {"experiment": "2.1", "seed": 1, "injections": (("heartbeat_loss", 0.3, 0.2),)}),
)


def digest_session(kwargs: dict[str, Any]) -> str:
    """sha256 over a recorded lockstep session: its result, per-period traces and monitor records."""
    from teleop.studies.lockstep import Injection, SessionSpec, run_session

    kw = dict(kwargs)
    kw["injections"] = tuple(Injection(*i) for i in kw.get("injections", ()))
    r = run_session(SessionSpec(record=True, **kw))
    h = hashlib.sha256()
    # result fields added after the digests were recorded, at their default (every recorded session
    # enabled), change the repr but not what ran: drop them so the recorded digests keep proving the
    # behaviour unchanged (a session that did not enable would still differ)
    h.update(repr(r).replace(", added_noise_n=0.0,", ",").replace(", enabled=True,", ",").encode())
    return h.hexdigest()


def all_digests(sessions: bool = True) -> dict[str, str]:
    out = {f"{seed}/{periods}/{det}": digest_world(seed, periods, det) for seed, periods, det in WORLDS}
    if sessions:
        out.update({f"session {name}": digest_session(kw) for name, kw in SESSIONS})
    return out


if __name__ == "__main__":
    digests = all_digests()
    DIGESTS.parent.mkdir(exist_ok=True)
    DIGESTS.write_text(json.dumps(digests, indent=1) + "\n", encoding="utf-8")
    print(f"wrote {len(digests)} digests to {DIGESTS}", file=sys.stderr)
