"""Loading force curves from files (CSV, a MAVLink ``.tlog`` or an MCAP recording of the rig).

Every problem a user can cause raises :class:`teleop.core.errors.UserError` with a
one-line message naming the file and, for CSV, the line and column.
"""

from __future__ import annotations

import csv
import io
import math
import os
from pathlib import Path
from typing import NamedTuple

import numpy as np

from detection.slope import FloatArray
from teleop.core.errors import UserError

#: accepted header names (case-insensitive), in order of preference
TIME_COLUMNS = ("t", "time", "time_s", "t_s")
FORCE_COLUMNS = ("force", "force_n", "fz")
#: no force sensor reads more (the paper's Nano-17: +-35 N); beyond it the slopes overflow float64
MAX_ABS_FORCE_N = 1e6
#: columns of a stream that is not the force sensor's (the slave's feedback: estimate, KR_opt, state)
_NOT_SENSOR_COLUMNS = ("kr_opt", "state")


class ForceCurve(NamedTuple):
    """A validated force record."""

    t_s: FloatArray  #: seconds, strictly increasing
    force_n: FloatArray  #: newtons, finite
    source: str  #: where it came from (path), for messages


def load_force_curve(
    path: str | os.PathLike[str],
    time_col: str | None = None,
    force_col: str | None = None,
    *,
    min_samples: int = 2,
    why: str = "",
) -> ForceCurve:
    """Read and validate a force curve.

    Parameters
    ----------
    path : path-like
        A CSV file with a header row (comma-separated; time column ``t``,
        ``time``, ``time_s`` or ``t_s`` in seconds, force column ``force``,
        ``force_n`` or ``fz`` in newtons, unless named explicitly), or a
        ``.tlog`` recorded from the rig (read by :mod:`plant.tlog`), or an
        ``.mcap`` recording (``slave --record``, ``demo --record``: its
        ``/rig/force`` channel, every sensor sample once). CSV
        cells may also be separated by ``;`` or tabs (taken from the header
        line); blank lines and lines starting with ``#`` are skipped.
    time_col, force_col : str, optional
        Column names to use instead of the defaults (CSV only).
    min_samples : int
        Fewer samples are an error (the detector needs a+b+1).
    why : str
        Why ``min_samples`` are needed, for the message (e.g. "a+b+1 with a=5, b=40").

    Raises
    ------
    teleop.core.errors.UserError
        Missing or unreadable file, no header or no data, unknown column,
        non-numeric or non-finite cell, time not strictly increasing, too few
        samples.
    """
    p = Path(path)
    name = str(path)
    if not p.exists():
        raise UserError(f"{name}: no such file")
    if p.is_dir():
        raise UserError(f"{name}: is a directory, not a force curve file")
    if p.suffix.lower() == ".tlog":
        if time_col is not None or force_col is not None:
            raise UserError(f"{name}: --time-col/--force-col apply to CSV files only, not to a .tlog")
        t, f = _read_tlog(p, name)
        rows = None
    elif p.suffix.lower() == ".mcap":
        if time_col is not None or force_col is not None:
            raise UserError(f"{name}: --time-col/--force-col apply to CSV files only, not to an .mcap")
        t, f = read_mcap_force(p, name)
        rows = None
    else:
        t, f, rows = _read_csv(p, name, time_col, force_col)
    validate_force_curve(t, f, name, min_samples=min_samples, rows=rows, why=why)
    return ForceCurve(t, f, name)


def validate_force_curve(
    t_s: FloatArray,
    force_n: FloatArray,
    source: str,
    *,
    min_samples: int = 2,
    rows: tuple[FloatArray, str, str, int, int] | None = None,
    why: str = "",
) -> None:
    """Check finiteness, strictly increasing time and length; raise UserError.

    ``rows`` (line numbers, time and force column names and their 1-based
    positions) lets messages name the CSV line and column; otherwise they name
    the sample index.
    """

    def where(index: int, which: str) -> str:
        if rows is None:
            return f"{source}: sample {index} ({which})"
        lines, t_name, f_name, t_pos, f_pos = rows
        col = f"column '{t_name}' ({t_pos})" if which == "time" else f"column '{f_name}' ({f_pos})"
        return f"{source} line {int(lines[index])}, {col}"

    for which, values in (("time", t_s), ("force", force_n)):
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            i = int(bad[0])
            raise UserError(f"{where(i, which)}: value {float(values[i])!r} is not finite")
    huge = np.flatnonzero(np.abs(force_n) > MAX_ABS_FORCE_N)
    if huge.size:
        i = int(huge[0])
        raise UserError(f"{where(i, 'force')}: value {float(force_n[i])!r} N is beyond +-{MAX_ABS_FORCE_N:g} N "
                        "(not a force in newtons; the slopes would overflow)")
    if t_s.size >= 2:
        back = np.flatnonzero(np.diff(t_s) <= 0)
        if back.size:
            i = int(back[0]) + 1
            raise UserError(
                f"{where(i, 'time')}: time {float(t_s[i])!r} s is not after the previous sample's {float(t_s[i - 1])!r} s"
                " (time must be strictly increasing)"
            )
    if t_s.size < min_samples:
        reason = f" ({why})" if why else ""
        raise UserError(f"{source}: {t_s.size} samples, at least {min_samples} needed{reason}")


def _read_tlog(p: Path, name: str) -> tuple[FloatArray, FloatArray]:
    try:
        from plant.tlog import read_force_curve
    except ImportError as exc:
        raise UserError(f"{name}: .tlog support not available ({exc})") from None
    try:
        t, f = read_force_curve(p)
    except UserError:
        raise
    except (OSError, ValueError, KeyError, EOFError) as exc:
        raise UserError(f"{name}: cannot read force samples from the .tlog: {exc}") from None
    return np.asarray(t, dtype=np.float64).ravel(), np.asarray(f, dtype=np.float64).ravel()


def read_mcap_force(p: Path, name: str) -> tuple[FloatArray, FloatArray]:
    """The sensor's samples in an MCAP recording: ``/rig/force`` (sensor-clock ``t_s``, each ``seq`` once).

    Raises
    ------
    UserError
        Not an MCAP file, or no ``/rig/force`` channel (an observer's recording
        holds the slave's feedback, not the sensor's samples: say so).
    """
    import json

    try:
        from mcap.exceptions import McapError
        from mcap.reader import make_reader
    except ImportError as exc:  # pragma: no cover - mcap is a base dependency
        raise UserError(f"{name}: reading MCAP needs the mcap package ({exc})") from None
    seen: set[int] = set()
    t: list[float] = []
    f: list[float] = []
    topics: set[str] = set()
    try:
        with p.open("rb") as fh:
            reader = make_reader(fh)
            summary = reader.get_summary()
            if summary is not None:
                topics = {c.topic for c in summary.channels.values()}
            for _schema, channel, message in reader.iter_messages():
                topics.add(channel.topic)
                if channel.topic != "/rig/force":
                    continue
                rec = json.loads(message.data)
                seq = int(rec["seq"])
                if seq in seen:
                    continue
                seen.add(seq)
                if rec.get("t_s") is None or rec.get("force_n") is None:
                    continue  # a non-finite sample (the slave faulted on it): not part of the curve
                t.append(float(rec["t_s"]))
                f.append(float(rec["force_n"]))
    except (McapError, OSError, ValueError, KeyError, TypeError, EOFError) as exc:
        raise UserError(f"{name}: cannot read the MCAP recording: {exc}") from None
    if not t:
        other = " (it holds the slave's feedback stream, not the sensor's samples: record with slave --record)" \
            if "/slave/feedback" in topics else ""
        raise UserError(f"{name}: no force-sensor samples (channel /rig/force) in this MCAP{other}")
    order = np.argsort(np.asarray(t), kind="stable")  # arrival order; the curve is in sensor time
    return np.asarray(t, dtype=np.float64)[order], np.asarray(f, dtype=np.float64)[order]


def stream_warnings(curve: ForceCurve, header: tuple[str, ...] = ()) -> list[str]:
    """What makes a curve a doubtful input for the detector (printed as warnings by ``detect``).

    - many consecutive samples repeat the previous value exactly: a resampled
      stream (the slave's 500 Hz feedback repeats each 100 Hz sensor sample),
      whose slopes are not the sensor's;
    - the file's columns are those of the slave's feedback (``kr_opt``, ``state``):
      a force *estimate*, not the sensor's samples.
    """
    out: list[str] = []
    folded = {h.strip().lower() for h in header}
    if folded and all(c in folded for c in _NOT_SENSOR_COLUMNS):
        out.append(f"{curve.source}: this is the slave's feedback stream (columns {', '.join(_NOT_SENSOR_COLUMNS)}), "
                   "a force estimate, not the force sensor's samples; detect force.csv, session.mcap or session.tlog instead")
    f = curve.force_n
    if f.size >= 10:
        # A quantised sensor repeats values where the force is flat, but most runs of equal
        # values are single samples; a stream that repeats each sample has runs of 2 or more.
        changes = np.flatnonzero(np.diff(f) != 0.0)
        runs = np.diff(np.concatenate(([-1], changes, [f.size - 1])))
        typical = float(np.median(runs))
        if typical >= 2.0:
            out.append(f"{curve.source}: samples come in runs of {typical:g} identical values (median of "
                       f"{runs.size} runs): a resampled stream, each sensor sample repeated, gives wrong slopes; "
                       "use the sensor's own samples (force.csv, session.mcap, session.tlog of demo --record)")
    return out


def csv_header(path: str | os.PathLike[str]) -> tuple[str, ...]:
    """The header row of a CSV file (empty for other files or on any problem)."""
    p = Path(path)
    if p.suffix.lower() in (".tlog", ".mcap"):
        return ()
    try:
        text = p.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError):
        return ()
    for row in csv.reader(io.StringIO(text, newline=""), delimiter=_delimiter(text)):
        if not _skip(row):
            return tuple(row)
    return ()


def _pick(header: list[str], wanted: str | None, defaults: tuple[str, ...], what: str, name: str) -> int:
    folded = [h.strip().lower() for h in header]
    for key in {k for k in folded if folded.count(k) > 1} & ({wanted.strip().lower()} if wanted else set(defaults)):
        cols = [str(i + 1) for i, k in enumerate(folded) if k == key]
        raise UserError(f"{name} line 1: {len(cols)} columns named '{key}' (columns {', '.join(cols)}); "
                        f"rename one, or name the one to use with --{what}-col")
    if wanted is not None:
        key = wanted.strip().lower()
        if key in folded:
            return folded.index(key)
        raise UserError(
            f"{name} line 1: no {what} column '{wanted}' (columns: {', '.join(h.strip() for h in header)})"
        )
    for key in defaults:
        if key in folded:
            return folded.index(key)
    raise UserError(
        f"{name} line 1: no {what} column (looked for {', '.join(defaults)}; "
        f"columns: {', '.join(h.strip() for h in header)}; name one with --{what}-col)"
    )


def _read_csv(
    p: Path, name: str, time_col: str | None, force_col: str | None
) -> tuple[FloatArray, FloatArray, tuple[FloatArray, str, str, int, int]]:
    try:
        text = p.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise UserError(f"{name}: not a UTF-8 text file ({exc.reason})") from None
    except OSError as exc:
        raise UserError(f"{name}: cannot open: {exc.strerror or exc}") from None
    reader = csv.reader(io.StringIO(text, newline=""), delimiter=_delimiter(text))
    try:
        header = next(reader, None)
        while header is not None and _skip(header):
            header = next(reader, None)
        if header is None:
            raise UserError(f"{name}: empty file (expected a header row, e.g. 't,force')")
        header_line = reader.line_num
        ti = _pick(header, time_col, TIME_COLUMNS, "time", name)
        fi = _pick(header, force_col, FORCE_COLUMNS, "force", name)
        t_name, f_name = header[ti].strip(), header[fi].strip()
        need = max(ti, fi) + 1
        times: list[float] = []
        forces: list[float] = []
        lines: list[int] = []
        for row in reader:
            if _skip(row):
                continue
            line = reader.line_num
            if len(row) < need:
                missing = t_name if len(row) <= ti else f_name
                raise UserError(
                    f"{name} line {line}: {len(row)} cell(s), no value for column '{missing}' "
                    f"({(ti if missing == t_name else fi) + 1})"
                )
            times.append(_number(row[ti], name, line, t_name, ti))
            forces.append(_number(row[fi], name, line, f_name, fi))
            lines.append(line)
    except csv.Error as exc:
        raise UserError(f"{name} line {reader.line_num}: malformed CSV: {exc}") from None
    if not times:
        raise UserError(f"{name}: header only, no data rows after line {header_line}")
    return (
        np.asarray(times, dtype=np.float64),
        np.asarray(forces, dtype=np.float64),
        (np.asarray(lines), t_name, f_name, ti + 1, fi + 1),
    )


def _skip(row: list[str]) -> bool:
    """Blank lines and ``#`` comment lines carry no data."""
    return not row or not any(cell.strip() for cell in row) or row[0].lstrip().startswith("#")


def _delimiter(text: str) -> str:
    """Comma, or ``;`` / tab when the header uses that instead (spreadsheet exports)."""
    for line in text.splitlines():
        if line.strip() and not line.lstrip().startswith("#"):
            for candidate in (",", ";", "\t"):
                if candidate in line:
                    return candidate
            break
    return ","


def _number(cell: str, name: str, line: int, column: str, index: int) -> float:
    text = cell.strip()
    try:
        if "_" in text:  # float() reads "1_000" as 1000: a typo or a locale's grouping, never data
            raise ValueError(text)
        value = float(text)
    except ValueError:
        shown = text if len(text) <= 40 else text[:37] + "..."
        raise UserError(f"{name} line {line}, column '{column}' ({index + 1}): '{shown}' is not a number") from None
    if not math.isfinite(value):
        raise UserError(f"{name} line {line}, column '{column}' ({index + 1}): value '{text}' is not finite")
    return value


#: default names of the drive's position (m) and velocity (m/s) columns of a CSV recording
POS_COLUMNS = ("pos_m", "position_m", "x_m")
VEL_COLUMNS = ("vel_mps", "velocity_mps", "v_mps")


def load_motion(curve: ForceCurve, pos_col: str | None = None, vel_col: str | None = None,
                why: str = "") -> tuple[FloatArray, FloatArray]:
    """The drive's position and velocity at each sample of ``curve`` (a motion-aware detector needs them).

    CSV: the columns ``pos_m`` and ``vel_mps`` (or ``--pos-col`` / ``--vel-col``)
    of the same rows. MCAP: the ``/rig/axis`` channel; ``.tlog``: the
    RIG_AXIS_STATE messages; for either, the drive's latest state at or before
    each force sample's time (what the slave knew when it stepped the
    detector; the first samples take the first state).

    Raises
    ------
    teleop.core.errors.UserError
        The recording has no such columns / channel (one line, naming what is
        missing and ``why`` it is needed), or a non-numeric or non-finite value.
    """
    p = Path(curve.source)
    name = curve.source
    suffix = p.suffix.lower()
    if suffix in (".mcap", ".tlog"):
        if pos_col is not None or vel_col is not None:
            raise UserError(f"{name}: --pos-col/--vel-col apply to CSV files only, not to a {suffix}")
        ts, xs, vs = _read_mcap_axis(p, name) if suffix == ".mcap" else _read_tlog_axis(p, name)
        if not ts.size:
            where = "channel /rig/axis" if suffix == ".mcap" else "RIG_AXIS_STATE messages"
            raise UserError(f"{name}: no drive state ({where}){why}")
        order = np.argsort(ts, kind="stable")
        ts, xs, vs = ts[order], xs[order], vs[order]
        k = np.clip(np.searchsorted(ts, curve.t_s, side="right") - 1, 0, ts.size - 1)
        return xs[k], vs[k]
    text = p.read_text(encoding="utf-8-sig")
    reader = csv.reader(io.StringIO(text, newline=""), delimiter=_delimiter(text))
    header = next(reader, None)
    while header is not None and _skip(header):
        header = next(reader, None)
    assert header is not None  # load_force_curve read it
    folded = [h.strip().lower() for h in header]
    missing = [w for w, opt, cols in (("position", pos_col, POS_COLUMNS), ("velocity", vel_col, VEL_COLUMNS))
               if not ((opt.strip().lower() in folded) if opt else any(c in folded for c in cols))]
    if missing:
        looked = " and ".join(f"{w} ({(pos_col if w == 'position' else vel_col) or ', '.join(POS_COLUMNS if w == 'position' else VEL_COLUMNS)})"
                              for w in missing)
        raise UserError(f"{name} line 1: no {looked} column{'s' if len(missing) > 1 else ''}{why}; "
                        f"columns: {', '.join(h.strip() for h in header)}; name them with --pos-col/--vel-col")
    pi = _pick(header, pos_col, POS_COLUMNS, "pos", name)
    vi = _pick(header, vel_col, VEL_COLUMNS, "vel", name)
    p_name, v_name = header[pi].strip(), header[vi].strip()
    xs_l: list[float] = []
    vs_l: list[float] = []
    for row in reader:
        if _skip(row):
            continue
        line = reader.line_num
        if len(row) <= max(pi, vi):
            raise UserError(f"{name} line {line}: {len(row)} cell(s), no value for column "
                            f"'{p_name if len(row) <= pi else v_name}'")
        xs_l.append(_number(row[pi], name, line, p_name, pi))
        vs_l.append(_number(row[vi], name, line, v_name, vi))
    if len(xs_l) != curve.t_s.size:  # pragma: no cover - the same rows as the force curve
        raise UserError(f"{name}: {len(xs_l)} motion rows for {curve.t_s.size} force samples")
    return np.asarray(xs_l, dtype=np.float64), np.asarray(vs_l, dtype=np.float64)


def _read_mcap_axis(p: Path, name: str) -> tuple[FloatArray, FloatArray, FloatArray]:
    import json

    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    t: list[float] = []
    x: list[float] = []
    v: list[float] = []
    try:
        with p.open("rb") as fh:
            for _schema, channel, message in make_reader(fh).iter_messages(topics=["/rig/axis"]):
                rec = json.loads(message.data)
                if rec.get("t_s") is None or rec.get("pos_m") is None or rec.get("vel_mps") is None:
                    continue
                t.append(float(rec["t_s"]))
                x.append(float(rec["pos_m"]))
                v.append(float(rec["vel_mps"]))
    except (McapError, OSError, ValueError, KeyError, TypeError, EOFError) as exc:
        raise UserError(f"{name}: cannot read the MCAP recording: {exc}") from None
    return np.asarray(t), np.asarray(x), np.asarray(v)


def _read_tlog_axis(p: Path, name: str) -> tuple[FloatArray, FloatArray, FloatArray]:
    from plant.dialect.convert import to_axis_state
    from plant.tlog import read_tlog

    t: list[float] = []
    x: list[float] = []
    v: list[float] = []
    try:
        for rec in read_tlog(p):
            if rec.msg.get_type() != "RIG_AXIS_STATE":
                continue
            s = to_axis_state(rec.msg)
            if math.isfinite(s.t_s) and math.isfinite(s.pos_m) and math.isfinite(s.vel_mps):
                t.append(s.t_s)
                x.append(s.pos_m)
                v.append(s.vel_mps)
    except (OSError, ValueError, KeyError, EOFError) as exc:
        raise UserError(f"{name}: cannot read drive states from the .tlog: {exc}") from None
    return np.asarray(t), np.asarray(x), np.asarray(v)
