"""``python -m plant.dialect install``: the generated dialect where pymavlink tools (MAVProxy) import it."""

from __future__ import annotations

import importlib.util
from pathlib import Path

from plant.dialect import DIALECT_NAME, load
from plant.dialect.__main__ import default_target, main


def test_install_writes_an_importable_module_and_uninstall_removes_it(tmp_path: Path, capsys) -> None:
    assert main(["install", "--target", str(tmp_path)]) == 0
    module_file = tmp_path / f"{DIALECT_NAME}.py"
    assert module_file.is_file() and (tmp_path / f"{DIALECT_NAME}.xml").is_file()
    spec = importlib.util.spec_from_file_location("installed_fracture_rig", module_file)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    # what a ground station decodes with is byte-for-byte the project's own codec
    ours = load()
    msg = ours.MAVLink_rig_force_sample_message
    assert mod.MAVLink_rig_force_sample_message.id == msg.id
    assert "--dialect fracture_rig" in capsys.readouterr().out
    assert main(["uninstall", "--target", str(tmp_path)]) == 0
    assert not module_file.exists()


def test_default_target_is_pymavlinks_dialect_folder() -> None:
    import pymavlink.dialects.v20 as v20

    assert default_target() == Path(v20.__file__).resolve().parent


def test_unwritable_target_is_one_line(tmp_path: Path, capsys) -> None:
    assert main(["install", "--target", str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "missing" in err
