"""Run pymavlink's own ``mavlogdump.py`` with the rig dialect available.

``mavlogdump.py --dialect fracture_rig`` on its own fails: pymavlink looks for
``pymavlink/dialects/v20/fracture_rig.py`` and, not finding it, tries to
regenerate it from a ``message_definitions`` folder the wheel does not ship.
This wrapper generates/locates the dialect (:func:`plant.dialect.load`), makes
it importable as ``pymavlink.dialects.v20.fracture_rig`` and then runs the
unmodified tool, passing every argument through::

    python -m plant.mavlogdump session.tlog
    python -m plant.mavlogdump --types RIG_FORCE_SAMPLE --format csv session.tlog

``--dialect fracture_rig`` is added unless you pass a ``--dialect``.
"""

from __future__ import annotations

import os
import runpy
import sys


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    os.environ["MAVLINK20"] = "1"
    from plant.dialect import DIALECT_NAME, load

    load()
    if not any(a == "--dialect" or a.startswith("--dialect=") for a in args):
        args = ["--dialect", DIALECT_NAME, *args]
    sys.argv = ["mavlogdump.py", *args]
    try:
        runpy.run_module("pymavlink.tools.mavlogdump", run_name="__main__", alter_sys=True)
    except SystemExit as exc:
        return int(exc.code or 0) if not isinstance(exc.code, str) else 1
    except BrokenPipeError:  # `... | head`
        sys.stderr.close()
        return 0
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
