"""``fracture-teleop train``: scored training attempts on the simulated rig, and the trainee's progress.

One attempt runs the same three processes as ``fracture-teleop demo`` (the
simulated rig, the real slave, the master with the trainee's joystick or a
virtual operator; secured as the demo: ``--keys DIR`` / ``--insecure``) on a case of the library (:mod:`sim_plant.cases`;
``--list-scenarios``), scores it from what the rig recorded
(:mod:`teleop.training.score`) and stores it in the training database
(:mod:`teleop.training.store`). ``--report`` shows a trainee's attempts, best
score per scenario and a progress plot. The recording of every attempt is
kept in ``<database folder>/attempts/<trainee>/<time>-<scenario>/``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from haptics.backends import BACKENDS
from haptics.operator_profiles import PROFILES
from teleop.core.errors import UserError

HELP = "training on the simulated rig: scored attempts on a case library, progress per trainee (SQLite)"

_DEVICES = tuple(BACKENDS)  #: haptics.backends
#: attempt length with a real joystick (a person needs longer than the virtual operator), s
_DEVICE_DURATION_S = 30.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--trainee", metavar="NAME", help="who trains (created at the first attempt)")
    which = parser.add_mutually_exclusive_group()
    which.add_argument("--scenario", metavar="NAME", help="the case to attempt (see --list-scenarios)")
    which.add_argument("--next", action="store_true",
                       help="the next case of the curriculum (the default): the first one not yet passed")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--list-scenarios", action="store_true", help="list the training cases")
    mode.add_argument("--report", action="store_true", help="the trainee's attempts, best per scenario, progress")
    parser.add_argument("--device", choices=_DEVICES, default="virtual",
                        help="the master's device: the virtual operator (default) or a force-feedback joystick")
    parser.add_argument("--operator", choices=tuple(PROFILES), default="steady", metavar="PROFILE",
                        help=f"virtual operator: {', '.join(PROFILES)} (default: steady)")
    parser.add_argument("--db", metavar="FILE", help="training database (default: <user data dir>/fracture-teleop/"
                                                     "training.sqlite, $XDG_DATA_HOME on Linux)")
    parser.add_argument("--seed", type=int, default=None,
                        help="rig and operator seed (default: the trainee's attempt count on the case, so every "
                             "attempt differs)")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help=f"attempt length (default: the case's; {_DEVICE_DURATION_S:g} s with a joystick)")
    parser.add_argument("--device-wait", type=float, default=30.0, metavar="S",
                        help="with a joystick: how long to wait for it to be plugged in (default 30 s)")
    parser.add_argument("--plot", metavar="OUT.png", help="with --report: save the progress plot")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("-v", "--verbose", action="store_true", help="children log their state changes")
    parser.add_argument("--rt-priority", type=int, default=10, metavar="N",  # teleop.rig_processes.RT_PRIORITY
                        help="run the simulated rig and the slave under SCHED_FIFO at priority N when this user "
                             "may, as the demo (default %(default)s; 0 = normal priority; otherwise one warning "
                             "line): on a loaded host a normal-priority rig stalls and a watchdog stops the attempt")
    from teleop.rig_processes import add_security_arguments

    add_security_arguments(parser)  # as the demo: secured by default (fresh credentials per attempt)


def run(args: argparse.Namespace) -> int:
    if args.list_scenarios:
        return _list(args)
    if args.trainee is None:
        raise UserError("--trainee NAME is required (or --list-scenarios)")
    trainee = _check_trainee(args.trainee)
    if not 0 <= args.rt_priority <= 99:
        raise UserError(f"--rt-priority {args.rt_priority}: must be 0 … 99")
    db = Path(args.db) if args.db else _default_db()
    if args.report:
        return _report(args, trainee, db)
    if args.plot:
        raise UserError("--plot goes with --report")
    return _attempt(args, trainee, db)


def _default_db() -> Path:
    from teleop.training.store import default_db_path

    return default_db_path()


def _check_trainee(name: str) -> str:
    name = name.strip()
    if not 1 <= len(name) <= 64 or not name.isprintable():
        raise UserError(f"--trainee {name!r}: expected 1 … 64 printable characters")
    return name


def _list(args: argparse.Namespace) -> int:
    from sim_plant.cases import CASES

    if args.json:
        print(json.dumps({"scenarios": [c.public() for c in CASES]}))
        return 0
    width = max(len(c.name) for c in CASES)
    print(f"{'scenario':<{width}}  level  description")
    for c in CASES:
        print(f"{c.name:<{width}}  {'*' * c.difficulty:<5}  {c.description}")
    return 0


# ---------------------------------------------------------------------------
# one attempt
# ---------------------------------------------------------------------------
def _attempt(args: argparse.Namespace, trainee: str, db_path: Path) -> int:
    import datetime as dt

    from sim_plant.cases import get_case
    from teleop.core.errors import EXIT_INTERRUPTED
    from teleop.training.attempt import ATTEMPT_FILE, load_trace, run_attempt
    from teleop.training.progress import next_case
    from teleop.training.score import ScoringConfig, score_attempt
    from teleop.training.store import StoreError, TrainingStore

    if args.seed is not None and args.seed < 0:
        raise UserError(f"--seed {args.seed}: must be a non-negative integer")
    if args.duration is not None and not 3.0 <= args.duration <= 600.0:
        raise UserError(f"--duration {args.duration} s: expected 3 … 600 s")
    if not 0.0 <= args.device_wait <= 600.0:
        raise UserError(f"--device-wait {args.device_wait} s: expected 0 … 600 s")
    scoring = ScoringConfig()
    # the database is checked before the trainee spends time on an attempt
    with TrainingStore.open(db_path) as store:
        best = store.best_scores(trainee)
        case = get_case(args.scenario) if args.scenario else next_case(best, scoring.pass_score)
        earlier = sum(1 for a in store.attempts(trainee) if a.scenario == case.name)
    seed = args.seed if args.seed is not None else earlier
    virtual = args.device == "virtual"
    duration = args.duration if args.duration is not None else (case.duration_s if virtual else _DEVICE_DURATION_S)
    started = dt.datetime.now(dt.timezone.utc)
    started_utc = started.isoformat(timespec="milliseconds").replace("+00:00", "Z")
    folder = (db_path.parent / "attempts" / _safe(trainee)
              / f"{started.strftime('%Y%m%dT%H%M%S.%f')[:-3]}Z-{case.name}")
    who = f"{args.operator} virtual operator" if virtual else f"{args.device} joystick"
    print(f"train: {trainee} on {case.name} (difficulty {case.difficulty}), {who}, {duration:g} s; "
          f"recording in {folder}", file=sys.stderr, flush=True)
    import tempfile

    from teleop.rig_processes import rt_priority_argv, session_keys

    with tempfile.TemporaryDirectory(prefix="fracture-train-") as scratch:
        keys = session_keys(args, Path(scratch))  # secrets: never into the attempt's recording
        run = run_attempt(case, folder, device=args.device, operator=args.operator, seed=seed, duration_s=duration,
                          device_wait_s=args.device_wait, verbose=args.verbose, keys=keys,
                          rt_argv=rt_priority_argv(args.rt_priority, prog="train"))
    if run.interrupted:
        print(f"fracture-teleop train: interrupted; not scored; the recording is kept in {folder}", file=sys.stderr)
        return EXIT_INTERRUPTED
    try:
        scored = score_attempt(load_trace(folder, run.reports), scoring)
    except UserError as exc:
        raise UserError(f"{exc}; not scored, the recording is kept in {folder}") from None
    result: dict[str, Any] = {
        "trainee": trainee, "scenario": case.name, "difficulty": case.difficulty, "device": args.device,
        "operator": args.operator if virtual else None, "seed": seed, "started_utc": started_utc,
        "secured": keys is not None,
        **scored.to_json_dict(),
        "recording": str(run.recording), "folder": str(folder),
    }
    # the result is on disk, beside the recording, before the database is touched
    kept = _keep(folder / ATTEMPT_FILE, result)
    try:
        with TrainingStore.open(db_path) as store:
            result["attempt_id"] = store.add_attempt(
                trainee, result, scenario=case.name, started_utc=started_utc, device=args.device,
                operator=result["operator"], seed=seed, recording=result["recording"])
            best = store.best_scores(trainee)
    except StoreError as exc:
        _print_attempt(result, args.json)
        where = f"its score and recording are kept in {folder} ({ATTEMPT_FILE})" if kept else (
            f"its recording is kept in {folder}, its score is printed above")
        raise StoreError(f"{exc}; the attempt was NOT stored: {where}") from None
    result["db"] = str(db_path)
    result["next_scenario"] = next_case(best, scoring.pass_score).name
    _keep(folder / ATTEMPT_FILE, result)
    _print_attempt(result, args.json)
    return 0


def _keep(path: Path, result: dict[str, Any]) -> bool:
    """Write the result beside the recording (atomically); a failure is reported, never fatal."""
    import os

    tmp = path.with_name(path.name + ".part")
    try:
        tmp.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
        os.replace(tmp, path)
    except OSError as exc:
        print(f"fracture-teleop train: warning: cannot write {path}: {exc.strerror or exc}", file=sys.stderr)
        return False
    return True


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name).strip(".") or "trainee"


def _fmt_value(v: Any, unit: str) -> str:
    if v is None:
        return "—"
    if unit == "":
        return f"{v:.0f}"
    digits = 0 if abs(v) >= 100 else 2
    return f"{v:.{digits}f} {unit}"


def _print_attempt(r: dict[str, Any], as_json: bool) -> None:
    from teleop.training.score import COMPONENTS

    if as_json:
        print(json.dumps(r), flush=True)
        return
    who = f"{r['operator']} virtual operator" if r["operator"] else f"{r['device']} joystick"
    print(f"train: {r['trainee']}, {r['scenario']} (difficulty {r['difficulty']}), {who}, {r['duration_s']:.1f} s")
    print(f"  score {r['score']:.1f} / 100" + ("" if r["reduced"] else "   (not reduced: the fragments never met)"))
    print(f"  {'component':<42} {'value':>11} {'sub':>5} {'points':>11}")
    for name, (unit, what) in COMPONENTS.items():
        c = r["components"][name]
        print(f"  {what:<42} {_fmt_value(c['value'], unit):>11} {c['subscore']:>5.0f} "
              f"{c['points']:>5.1f}/{c['weight']:<5g}")
    print(f"  weakest: {COMPONENTS[r['weakest']][1]}. {r['feedback']}")
    if r["disturbed"]:
        print(f"  note: the host disturbed this attempt ({', '.join(sorted(set(r['system_faults'])))}); "
              "those faults are not counted, but the score may not reflect your handling")
    if "attempt_id" in r:
        print(f"  stored as attempt {r['attempt_id']} in {r['db']}; next scenario: {r['next_scenario']}")
    print(f"  recording: {r['recording']}")


# ---------------------------------------------------------------------------
# the report
# ---------------------------------------------------------------------------
def _report(args: argparse.Namespace, trainee: str, db_path: Path) -> int:
    from teleop.training.progress import plot_progress, report
    from teleop.training.score import ScoringConfig
    from teleop.training.store import TrainingStore

    with TrainingStore.open(db_path, create=False) as store:
        attempts = store.attempts(trainee)
        if not attempts:
            known = store.trainees()
            raise UserError(f"no attempts of trainee {trainee!r} in {db_path}"
                            + (f" (trainees: {', '.join(known)})" if known else ""))
    rep = report(trainee, attempts, ScoringConfig().pass_score)
    if args.plot:
        out = Path(args.plot)
        try:
            plot_progress(rep, out)
        except OSError as exc:
            raise UserError(f"--plot {out}: {exc.strerror or exc}") from None
        rep["plot"] = str(out)
    if args.json:
        print(json.dumps(rep))
        return 0
    print(f"train report: {trainee}, {len(attempts)} attempt(s) in {db_path}")
    print(f"  {'#':>3} {'started (UTC)':<24} {'scenario':<20} {'score':>6}  {'peak N':>7} {'coll':>4} "
          f"{'clamp':>5} {'jerk':>6}  weakest")
    for i, a in enumerate(rep["attempts"], start=1):
        weakest = a.get("weakest") or ""
        peak = a.get("peak_contact_force_n")
        jerk = a.get("jerk_rms_n_per_s2")
        print(f"  {i:>3} {a['started_utc']:<24} {a['scenario']:<20} {a['score']:>6.1f}  "
              f"{(peak if peak is not None else float('nan')):>7.2f} {a.get('collisions') or 0:>4.0f} "
              f"{a.get('clamps') or 0:>5.0f} {(jerk if jerk is not None else float('nan')):>6.0f}  {weakest}"
              + ("  (disturbed)" if a["disturbed"] else ""))
    print("  best per scenario: " + ", ".join(f"{k} {v['score']:.1f}" for k, v in rep["best"].items()))
    print(f"  passed (>= {rep['pass_score']:g}): {', '.join(rep['passed']) or 'none yet'}; "
          f"next: {rep['next_scenario']}")
    if args.plot:
        print(f"  progress plot: {rep['plot']}")
    return 0
