"""One attempt on the simulated rig: run the three processes, read back what they recorded.

:func:`run_attempt` runs ``sim-plant`` (with ``--truth``: the rig's ground
truth per step), the real ``slave`` (with its tlog and feedback CSV) and the
``master`` (with ``--record-commands``) through
:func:`teleop.rig_processes.run_rig_session` — the same processes as
``fracture-teleop demo`` — into the attempt's recording folder.
:func:`load_trace` turns that folder into an
:class:`~teleop.training.score.AttemptTrace` for the pure scorer, so a
recorded attempt can be re-scored at any time.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sim_plant.cases import TrainingCase
from teleop.core.errors import UserError
from teleop.core.jsonable import json_safe
from teleop.training.score import AttemptTrace

#: what an attempt's folder holds (MCAP when the demo records one)
TRUTH_FILE = "truth.csv"
COMMANDS_FILE = "commands.csv"
REPORTS_FILE = "reports.json"
ATTEMPT_FILE = "attempt.json"


@dataclass(frozen=True, slots=True)
class AttemptRun:
    """A finished run: where it is recorded and the processes' reports."""

    folder: Path
    reports: dict[str, Any]
    interrupted: bool

    @property
    def recording(self) -> Path:
        """The attempt's recording: the MCAP if the session wrote one, else the slave's tlog."""
        mcap = self.folder / "session.mcap"
        return mcap if mcap.exists() else self.folder / "session.tlog"


def run_attempt(case: TrainingCase, folder: Path, *, device: str, operator: str, seed: int,
                duration_s: float, device_wait_s: float = 30.0, verbose: bool = False,
                keys: Path | None = None, rt_argv: tuple[str, ...] = ()) -> AttemptRun:
    """Run one attempt of ``case`` into ``folder`` (created; must not exist).

    ``keys``: the credentials folder (mutual TLS, signed rig link), as the demo; None: insecure.
    ``rt_argv``: ``("--rt-priority", "N")`` for the rig and the slave, as the demo runs them
    (:func:`teleop.rig_processes.rt_priority_argv`); () for normal priority.
    """
    from teleop.rig_processes import RigSessionSpec, run_rig_session

    try:
        folder.mkdir(parents=True, exist_ok=False)
    except OSError as exc:
        raise UserError(f"cannot create the attempt's folder {folder}: {exc.strerror or exc}") from None
    spec = RigSessionSpec(
        duration_s=duration_s, rig_argv=("--scenario", case.name), gap_mm=case.gap_for(seed), seed=seed,
        device=device, operator=operator, device_wait_s=device_wait_s, record=folder,
        plant_argv=("--truth", str(folder / TRUTH_FILE), *rt_argv), slave_argv=rt_argv,
        master_argv=("--record-commands", str(folder / COMMANDS_FILE)),
        label="train", verbose=verbose, keys=keys,
    )
    result = run_rig_session(spec, folder)
    reports = {"master": result.master, "slave": result.slave, "plant": result.plant,
               "endpoints": result.endpoints}
    (folder / REPORTS_FILE).write_text(json.dumps(json_safe(reports)) + "\n", encoding="utf-8")
    return AttemptRun(folder, reports, result.interrupted)


def _read_csv(path: Path, columns: tuple[str, ...]) -> dict[str, np.ndarray]:
    if not path.exists():
        raise UserError(f"{path}: missing (the attempt's recording is incomplete)")
    try:
        with open(path, encoding="utf-8") as f:
            header = f.readline().strip().split(",")
            missing = [c for c in columns if c not in header]
            if missing:
                raise UserError(f"{path}: no column {', '.join(missing)}")
            data = np.loadtxt(f, delimiter=",", ndmin=2, usecols=[header.index(c) for c in columns])
    except ValueError as exc:
        raise UserError(f"{path}: not a recording of numbers ({exc})") from None
    if data.size == 0:
        data = np.zeros((0, len(columns)))
    return {c: data[:, i] for i, c in enumerate(columns)}


def load_trace(folder: Path, reports: dict[str, Any] | None = None) -> AttemptTrace:
    """The trace of the attempt recorded in ``folder`` (its reports: ``reports.json`` if not given)."""
    if reports is None:
        try:
            reports = json.loads((folder / REPORTS_FILE).read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise UserError(f"{folder / REPORTS_FILE}: cannot read the processes' reports ({exc})") from None
    m, s, p = reports.get("master") or {}, reports.get("slave") or {}, reports.get("plant") or {}
    start, stop = m.get("start_wall_s"), m.get("stop_wall_s")
    if not (isinstance(start, (int, float)) and isinstance(stop, (int, float)) and math.isfinite(start)
            and math.isfinite(stop)):
        raise UserError("the master never started its loop (no slave answered): nothing to score")
    truth = _read_csv(folder / TRUTH_FILE, ("wall_s", "pos_m", "contact_gap_m", "contact_force_n", "in_contact"))
    commands = _read_csv(folder / COMMANDS_FILE, ("wall_s", "force_cmd_n", "deadman"))
    gap0 = float(truth["contact_gap_m"][0]) if truth["contact_gap_m"].size else 0.0
    system: list[tuple[float, str]] = [
        (float(t), "LINK_LOST") for t, c in m.get("cues", []) if c == "LINK_LOST"
    ]
    if "command_timeout_wall_s" in p:  # the drive's timeouts, each with its time
        system += [(float(t), "COMMAND_TIMEOUT") for t in p["command_timeout_wall_s"]]
    elif p.get("command_timeouts"):  # an older sim-plant: a count only, attributed to the attempt
        system += [(math.nan, "COMMAND_TIMEOUT")] * int(p["command_timeouts"])
    return AttemptTrace(
        start_wall_s=float(start), stop_wall_s=float(stop),
        truth_wall_s=truth["wall_s"], truth_pos_m=truth["pos_m"], truth_contact_force_n=truth["contact_force_n"],
        truth_in_contact=truth["in_contact"] > 0.5, truth_gap0_m=gap0,
        command_wall_s=commands["wall_s"], command_force_n=commands["force_cmd_n"],
        command_deadman=commands["deadman"] > 0.5,
        slave_states=tuple((float(t), str(n)) for t, n in s.get("states", [])),
        slave_faults=tuple((float(t), str(n)) for t, n in s.get("faults", [])),
        system_events=tuple(system),
    )
