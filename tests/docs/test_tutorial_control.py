"""docs/tutorial_control.md runs: every ```python block, in order, in one namespace (its asserts are the test)."""

from __future__ import annotations

import re
from pathlib import Path

import matplotlib

TUTORIAL = Path(__file__).resolve().parents[2] / "docs" / "tutorial_control.md"


def test_tutorial_runs_and_its_stated_agreement_holds(capsys) -> None:
    matplotlib.use("Agg")
    blocks = re.findall(r"^```python\n(.*?)^```", TUTORIAL.read_text(encoding="utf-8"), flags=re.S | re.M)
    assert len(blocks) >= 6
    namespace: dict[str, object] = {"__name__": "tutorial"}
    for i, code in enumerate(blocks):
        exec(compile(code, f"{TUTORIAL.name} block {i + 1}", "exec"), namespace)  # noqa: S102 - our own docs
    out = capsys.readouterr().out
    assert "nlsys: contact at" in out and "lockstep: contact at" in out and "dual_damping" in out
