"""``python -m plant.dialect install``: make MAVLink ground stations (MAVProxy, mavlogdump) decode the rig's messages.

pymavlink-based tools load a dialect by importing
``pymavlink.dialects.v20.<name>``. This project generates that module on
first use into a private cache (:func:`plant.dialect.load`), which other
programs do not see: ``mavproxy.py --dialect fracture_rig`` fails and, unable
to parse the rig's frames, MAVProxy reports most of the link as lost.
``install`` writes the generated module (and the XML it came from) into the
installed pymavlink's ``dialects/v20`` folder (or ``--target DIR``); then::

    MAVLINK20=1 mavproxy.py --master=udpin:0.0.0.0:14560 --dialect fracture_rig

``uninstall`` removes exactly those files again; ``path`` prints where they go.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

from plant.dialect import DIALECT_NAME, XML_FILES, generated_dir

#: what install writes (beside the module: its XML files, for tools that regenerate from them)
def _files() -> list[tuple[Path, str]]:
    src = generated_dir()
    return [(src / f"{DIALECT_NAME}.py", f"{DIALECT_NAME}.py"), *((x, x.name) for x in XML_FILES[:1])]


def default_target() -> Path:
    """The installed pymavlink's ``dialects/v20`` folder."""
    import pymavlink.dialects.v20 as v20

    return Path(v20.__file__).resolve().parent


def install(target: Path) -> list[Path]:
    """Copy the generated module and its XML into ``target``; returns the files written."""
    if not target.is_dir():
        raise OSError(f"{target}: no such folder")
    written = []
    for src, name in _files():
        dst = target / name
        tmp = target / f".{name}.tmp"
        shutil.copyfile(src, tmp)
        tmp.replace(dst)  # atomic: a running tool never imports half a file
        written.append(dst)
    return written


def uninstall(target: Path) -> list[Path]:
    removed = []
    for _src, name in _files():
        p = target / name
        if p.exists():
            p.unlink()
            removed.append(p)
    return removed


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m plant.dialect", description=__doc__.splitlines()[0])
    ap.add_argument("action", choices=("install", "uninstall", "path"))
    ap.add_argument("--target", type=Path, default=None, metavar="DIR",
                    help="folder to write to (default: the installed pymavlink's dialects/v20)")
    args = ap.parse_args(argv)
    target = args.target or default_target()
    try:
        if args.action == "path":
            print(target)
        elif args.action == "install":
            for p in install(target):
                print(f"installed {p}")
            print(f"MAVProxy: MAVLINK20=1 mavproxy.py --master=... --dialect {DIALECT_NAME}")
        else:
            removed = uninstall(target)
            print("\n".join(f"removed {p}" for p in removed) or f"nothing of {DIALECT_NAME} in {target}")
    except OSError as exc:
        print(f"python -m plant.dialect {args.action}: {target}: {exc.strerror or exc} "
              "(a system-wide pymavlink needs write access: use a virtualenv, or --target)", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
