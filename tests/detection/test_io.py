"""Loading force curves: column names, CSV details, every bad input named by file/line/column."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from detection.io import load_force_curve
from teleop.core.errors import UserError


def _write(tmp_path, text: str, name: str = "curve.csv"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


@pytest.mark.parametrize("header", ["t,force", "time,force_n", "TIME_S, Fz", "index,t_s,fz,fx"])
def test_default_column_names(tmp_path, header):
    cols = [h.strip() for h in header.split(",")]
    rows = []
    for i in range(5):
        values = {"index": str(i), "fx": "9"}
        row = [values.get(c, "") for c in cols]
        row[[c.lower() for c in cols].index(next(c for c in cols if c.lower() in ("t", "time", "time_s", "t_s")).lower())] = f"{0.01 * i}"
        row[[c.lower() for c in cols].index(next(c for c in cols if c.lower() in ("force", "force_n", "fz")).lower())] = f"{-0.5 * i}"
        rows.append(",".join(row))
    path = _write(tmp_path, header + "\n" + "\n".join(rows) + "\n")
    curve = load_force_curve(path)
    np.testing.assert_allclose(curve.t_s, 0.01 * np.arange(5))
    np.testing.assert_allclose(curve.force_n, -0.5 * np.arange(5))
    assert curve.source == str(path)


def test_explicit_columns_bom_blank_lines_and_spaces(tmp_path):
    path = tmp_path / "c.csv"
    path.write_bytes("\ufeffstamp, load ,other\n\n 0.0 , 1.5 ,x\n0.1,1.25,y\n\n0.2,1.0,z\n".encode())
    curve = load_force_curve(path, time_col="stamp", force_col="LOAD")
    np.testing.assert_allclose(curve.t_s, [0.0, 0.1, 0.2])
    np.testing.assert_allclose(curve.force_n, [1.5, 1.25, 1.0])


@pytest.mark.parametrize("sep", [";", "\t"])
def test_other_separators_and_comment_lines(tmp_path, sep):
    text = "# recorded 2024-02-07, Nano-17, 100 Hz\n" + sep.join(["t", "fz"]) + "\n"
    text += "".join(f"{0.01 * i}{sep}{-0.5 * i}\n" for i in range(4)) + "# end\n"
    curve = load_force_curve(_write(tmp_path, text))
    np.testing.assert_allclose(curve.force_n, -0.5 * np.arange(4))


def test_line_numbers_count_comment_and_blank_lines(tmp_path):
    path = _write(tmp_path, "# comment\n\nt,force\n0,1\n# note\n0.1,x\n")
    with pytest.raises(UserError, match="line 6, column 'force'"):
        load_force_curve(path)


@pytest.mark.parametrize(
    "text, kwargs, match",
    [
        ("", {}, r"empty file"),
        ("\n\n", {}, r"empty file"),
        ("t,force\n", {}, r"header only, no data rows after line 1"),
        ("a,b\n0,1\n", {}, r"line 1: no time column \(looked for t, time"),
        ("t,b\n0,1\n", {}, r"line 1: no force column"),
        ("t,force\n0,1\n", {"time_col": "stamp"}, r"line 1: no time column 'stamp' \(columns: t, force\)"),
        ("t,force\n0,1\n0.1,abc\n", {}, r"line 3, column 'force' \(2\): 'abc' is not a number"),
        ("t,force\n0,1\nzero,1\n", {}, r"line 3, column 't' \(1\): 'zero' is not a number"),
        ("t,force\n0,1\n0.1,\n", {}, r"line 3, column 'force' \(2\): '' is not a number"),
        ("t,force\n0,1\n0.1\n", {}, r"line 3: 1 cell\(s\), no value for column 'force' \(2\)"),
        ("t,force\n0,1\n0.1,nan\n", {}, r"line 3, column 'force' \(2\): value 'nan' is not finite"),
        ("t,force\n0,1\n0.1,-inf\n", {}, r"line 3, column 'force' \(2\): value '-inf' is not finite"),
        ("t,force\n0,1\ninf,1\n", {}, r"line 3, column 't' \(1\): value 'inf' is not finite"),
        ("t,force\n0,1\n0.1,2\n0.1,3\n", {}, r"line 4, column 't' \(1\): time 0.1 s is not after .* 0.1 s"),
        ("t,force\n0,1\n0.2,2\n\n0.1,3\n", {}, r"line 5, column 't' \(1\): time 0.1 s is not after"),
        ("t,force\n0,1\n0.1,2\n", {"min_samples": 46, "why": "a+b+1 with a=5, b=40"},
         r"2 samples, at least 46 needed \(a\+b\+1 with a=5, b=40\)"),
    ],
)
def test_bad_csv_raises_user_error_naming_the_place(tmp_path, text, kwargs, match):
    path = _write(tmp_path, text)
    with pytest.raises(UserError, match=match) as info:
        load_force_curve(path, **kwargs)
    message = str(info.value)
    assert message.startswith(str(path)) and "\n" not in message


def test_missing_file_directory_and_binary(tmp_path):
    with pytest.raises(UserError, match="nosuch.csv: no such file"):
        load_force_curve(tmp_path / "nosuch.csv")
    with pytest.raises(UserError, match="is a directory"):
        load_force_curve(tmp_path)
    binary = tmp_path / "b.csv"
    binary.write_bytes(b"t,force\n\xff\xfe\x00\x01,2\n")
    with pytest.raises(UserError, match="not a UTF-8 text file"):
        load_force_curve(binary)


def test_tlog_unavailable_is_a_user_error(tmp_path, monkeypatch):
    path = tmp_path / "session.tlog"
    path.write_bytes(b"\x00" * 16)
    monkeypatch.setitem(sys.modules, "plant.tlog", None)  # import fails
    with pytest.raises(UserError, match="tlog support not available"):
        load_force_curve(path)
    with pytest.raises(UserError, match="CSV files only"):
        load_force_curve(path, time_col="t")


def test_tlog_recorded_by_the_plant_is_read_and_validated(tmp_path):
    tlog = pytest.importorskip("plant.tlog")
    from plant.dialect import convert, load
    from plant.interface import ForceSample

    mav = load().MAVLink(None, 1, 1)
    path = tmp_path / "session.tlog"
    with tlog.TlogWriter(path) as writer:
        for i in range(60):
            writer.write(convert.encode(ForceSample(100.0 + 0.01 * i, 3.0 - 0.02 * i, i)).pack(mav), 1.7e9 + i)
    curve = load_force_curve(path, min_samples=46)
    np.testing.assert_allclose(curve.t_s, 100.0 + 0.01 * np.arange(60), atol=2e-6)
    np.testing.assert_allclose(curve.force_n, 3.0 - 0.02 * np.arange(60), rtol=1e-6)
    with pytest.raises(UserError, match=r"60 samples, at least 100 needed"):
        load_force_curve(path, min_samples=100)
