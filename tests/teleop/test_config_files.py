"""Malformed slave configuration files: always one line and exit 2, never "internal error" (issue 10 item 8).

Each file is given to ``fracture-teleop slave --config`` (in-process :func:`teleop.cli.main`; the
configuration is read before any link opens), plus a property test over arbitrary parsed data.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from teleop.cli import main
from teleop.core.errors import ConfigError
from teleop.slave import SlaveConfig

DEEP = 200_000

MALFORMED: dict[str, bytes] = {
    "non_utf8.toml": b"control_rate_hz = 1000\n# \xff\xfe latin-1 comment\n",
    "non_utf8.json": b'{"hold_mode": "\xe9"}',
    "deep_array.json": b"[" * DEEP + b"]" * DEEP,
    "deep_object.json": b'{"a":' * DEEP + b"1" + b"}" * DEEP,
    "deep_array.toml": b"a = " + b"[" * DEEP + b"]" * DEEP + b"\n",
    "deep_table.toml": b"x = " + b"{a = " * 5000 + b"1" + b"}" * 5000 + b"\n",
    "int_10e400.json": b'{"control_rate_hz": 1' + b"0" * 400 + b"}",
    "int_10e400.toml": b"control_rate_hz = 1" + b"0" * 400 + b"\n",
    "float_1e400.json": b'{"limits": {"max_speed_mps": 1e400}}',
    "float_1e400.toml": b"[limits]\nmax_speed_mps = 1e400\n",
    "int_5000_digits.json": b'{"control_rate_hz": ' + b"9" * 5000 + b"}",
    "huge_window.json": b'{"detector": {"a": 1' + b"0" * 46 + b"}}",
    "string_speed.toml": b'[limits]\nmax_speed_mps = "fast"\n',
    "date_speed.toml": b"[limits]\nmax_speed_mps = 2024-01-01\n",
    "null_speed.json": b'{"limits": {"max_speed_mps": null}}',
    "list_section.toml": b"limits = [1, 2]\n",
    "top_level_list.json": b"[1, 2]",
    "top_level_string.json": b'"slave"',
    "list_mode.toml": b"hold_mode = [1]\n",
    "bool_rate.json": b'{"control_rate_hz": true}',
    "unknown_key.toml": b"speed = 1\n",
    "nested_list_value.json": b'{"limits": {"max_speed_mps": [[[[[[0.01]]]]]]}}',
    "empty.json": b"",
    "binary.toml": bytes(range(256)),
}


@pytest.mark.parametrize("name", sorted(MALFORMED))
def test_malformed_configuration_file_is_one_line_and_exit_2(
    name: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / name
    path.write_bytes(MALFORMED[name])
    status = main(["slave", "--plant", "udp:127.0.0.1:9", "--config", str(path), "--duration", "1"])
    err = capsys.readouterr().err
    assert status == 2, err
    assert err.count("\n") == 1 and "internal error" not in err and "Traceback" not in err, err
    assert str(path) in err and len(err) < 400, err  # names the file, and stays a short line


def test_malformed_files_in_a_real_process(tmp_path: Path) -> None:
    """The same through the installed entry point (a fresh interpreter's recursion limit and int limits)."""
    for name in ("non_utf8.toml", "deep_array.json", "int_10e400.toml"):
        path = tmp_path / name
        path.write_bytes(MALFORMED[name])
        r = subprocess.run([sys.executable, "-m", "teleop", "slave", "--plant", "udp:127.0.0.1:9", "--config", str(path)],
                           capture_output=True, text=True, timeout=60, env=dict(os.environ))
        assert r.returncode == 2 and r.stderr.count("\n") == 1 and "internal error" not in r.stderr, (name, r.stderr)


_SCALARS = st.one_of(
    st.none(), st.booleans(), st.integers(min_value=-(10**500), max_value=10**500),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8),
)
_JSONISH = st.recursive(_SCALARS, lambda inner: st.one_of(st.lists(inner, max_size=3),
                                                         st.dictionaries(st.text(max_size=6), inner, max_size=3)),
                        max_leaves=12)
_KEYS = st.sampled_from(["control_rate_hz", "sensor_rate_hz", "hold_mode", "neutral_band_n", "limits", "admittance",
                         "estimator", "clamp", "watchdog", "detector", "status_rate_hz"])
_SUBKEYS = st.sampled_from(["max_speed_mps", "mass_kg", "a", "b", "noise_n", "extrapolate", "threshold",
                            "heartbeat_timeout_s", "clamp_speed_mps", "optimized", "force_limit_n"])
_CONFIGS = st.dictionaries(_KEYS, st.one_of(_JSONISH, st.dictionaries(_SUBKEYS, _JSONISH, max_size=4)), max_size=4)


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_CONFIGS)
def test_any_parsed_file_gives_a_config_or_a_one_line_config_error(data: dict[str, object]) -> None:
    """Whatever a TOML/JSON parser can return, from_mapping answers with a SlaveConfig or a ConfigError."""
    try:
        cfg = SlaveConfig.from_mapping(data, source="f.json")
    except ConfigError as exc:
        text = str(exc)
        assert "\n" not in text and text.startswith("f.json: ") and len(text) < 400, text
    else:
        assert isinstance(cfg, SlaveConfig)
        json.dumps(cfg.to_json_dict())  # a configuration that loads is a plain, finite one
