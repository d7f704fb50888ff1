"""The rig's MAVLink 2 dialect: ``fracture_rig.xml`` and its generated Python module.

The XML beside this file is the single wire definition of the rig's messages
(ids 48000-48099, a private range); it includes pymavlink's ``common.xml`` so
HEARTBEAT and STATUSTEXT are the standard ones. :func:`load` generates the
Python module with pymavlink's own ``mavgen`` on first use into a per-user
cache keyed by the hash of the XML files and the pymavlink version, and imports
it as ``pymavlink.dialects.v20.fracture_rig`` -- so ``mavutil`` and
``mavlogdump.py --dialect fracture_rig`` find it in this process (see
:mod:`plant.mavlogdump`). Generated code is never edited and never committed.

Cache location: ``$FRACTURE_TELEOP_CACHE`` if set, else
``$XDG_CACHE_HOME/fracture-teleop`` (default ``~/.cache/fracture-teleop``),
then ``mavlink/fracture_rig-<hash>/``; if that is not writable, a folder under
the system temp dir.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import importlib
import importlib.util
import io
import os
import shutil
import sys
import tempfile
from pathlib import Path
from types import ModuleType

DIALECT_NAME = "fracture_rig"
DIALECT_DIR = Path(__file__).resolve().parent
XML_PATH = DIALECT_DIR / f"{DIALECT_NAME}.xml"
#: the XML files the dialect is built from (its own and the included ones)
XML_FILES = (XML_PATH, DIALECT_DIR / "common.xml", DIALECT_DIR / "standard.xml", DIALECT_DIR / "minimal.xml")

#: message ids reserved for this project's messages
MSG_ID_RANGE = range(48000, 48100)

MODULE_NAME = f"pymavlink.dialects.v20.{DIALECT_NAME}"

#: the dialect's ``<version>`` (docs/protocol.md, "Dialect versions"): 2 added the commander lease
#: (RIG_AXIS_CONFIG.commander_lease_ms, RIG_STATUS.commander_idle_ms), as extension fields
DIALECT_VERSION = 2


def dialect_hash() -> str:
    """Hash of the XML files and the pymavlink version: the cache key (16 hex digits)."""
    import pymavlink

    h = hashlib.sha256(getattr(pymavlink, "__version__", "unknown").encode())
    for path in XML_FILES:
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def cache_root() -> Path:
    """The per-user cache folder of this project."""
    explicit = os.environ.get("FRACTURE_TELEOP_CACHE")
    if explicit:
        return Path(explicit)
    xdg = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(xdg) / "fracture-teleop"


def _generate(target: Path) -> None:
    """Run mavgen into a fresh folder beside ``target`` and move it in place atomically."""
    from pymavlink.generator import mavgen

    target.parent.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=".gen-", dir=target.parent))
    try:
        opts = mavgen.Opts(str(work / DIALECT_NAME), wire_protocol="2.0", language="Python3", validate=True)
        chatter = io.StringIO()  # mavgen narrates every step on stdout
        with contextlib.redirect_stdout(chatter):
            ok = mavgen.mavgen(opts, [str(XML_PATH)])
        if not ok or not (work / f"{DIALECT_NAME}.py").is_file():
            raise RuntimeError(f"mavgen failed on {XML_PATH}: {chatter.getvalue().strip()[-500:]}")
        try:
            os.rename(work, target)
        except OSError:
            if not (target / f"{DIALECT_NAME}.py").is_file():  # not a concurrent winner: a real failure
                raise
    finally:
        shutil.rmtree(work, ignore_errors=True)


def generated_dir() -> Path:
    """Folder holding the generated ``fracture_rig.py`` (generating it if needed)."""
    key = f"{DIALECT_NAME}-{dialect_hash()}"
    candidates = [cache_root() / "mavlink" / key, Path(tempfile.gettempdir()) / f"fracture-teleop-{os.getuid()}" / key]
    last_error: OSError | None = None
    for folder in candidates:
        if (folder / f"{DIALECT_NAME}.py").is_file():
            return folder
        try:
            _generate(folder)
            return folder
        except OSError as exc:  # read-only cache: try the next place
            last_error = exc
    raise RuntimeError(f"cannot generate the MAVLink dialect into {candidates}: {last_error}")


def _ensure_bytecode(source: Path) -> None:
    """Compile the 1.8 MB module once: compiling it costs ~0.3 s per process otherwise.

    Written explicitly because PYTHONDONTWRITEBYTECODE (set in many
    containers) stops the import system from caching it; reading still works.
    """
    import py_compile

    cached = Path(importlib.util.cache_from_source(str(source)))
    if cached.is_file():
        return
    with contextlib.suppress(OSError, py_compile.PyCompileError):  # only a speed-up
        py_compile.compile(str(source), cfile=str(cached), doraise=True)


@functools.cache
def load() -> ModuleType:
    """Import (generating on first use) the dialect's pymavlink module.

    Returns
    -------
    module
        ``pymavlink.dialects.v20.fracture_rig``: message classes
        (``MAVLink_rig_force_sample_message`` ...), enums and the ``MAVLink``
        codec class.
    """
    import pymavlink.dialects.v20 as v20

    folder = generated_dir()
    source = folder / f"{DIALECT_NAME}.py"
    _ensure_bytecode(source)
    if str(folder) not in v20.__path__:  # lets mavutil.set_dialect("fracture_rig") find it
        v20.__path__.append(str(folder))
    # Import from our file explicitly: a stray fracture_rig.py earlier on the
    # package path (e.g. left by pymavlink's own on-the-fly generator) must not win.
    spec = importlib.util.spec_from_file_location(MODULE_NAME, source)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[MODULE_NAME] = module
    spec.loader.exec_module(module)
    setattr(v20, DIALECT_NAME, module)  # mavutil.set_dialect looks it up as an attribute
    return module


# --- addresses and rates every node uses (docs/protocol.md) ------------------

#: the rig (real or simulated): system 1, component MAV_COMP_ID_AUTOPILOT1
RIG_SYSTEM_ID = 1
RIG_COMPONENT_ID = 1
#: the slave's plant link: a ground-station-like address
SLAVE_SYSTEM_ID = 255
SLAVE_COMPONENT_ID = 190
#: HEARTBEAT period of every node
HEARTBEAT_PERIOD_S = 1.0
#: RIG_STATUS period (also sent at once after a refused command)
STATUS_PERIOD_S = 0.5
#: RIG_SENSOR_CONFIG and RIG_AXIS_CONFIG period
CONFIG_PERIOD_S = 1.0
