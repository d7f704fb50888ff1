"""evaluate on the base install: ruptures (the hindsight bound) is checked before the work, never after it."""

from __future__ import annotations

import sys

import pytest


def test_importing_evaluate_and_the_baselines_needs_no_ruptures(monkeypatch: pytest.MonkeyPatch) -> None:
    import importlib

    monkeypatch.setitem(sys.modules, "ruptures", None)  # "not installed"
    for name in [m for m in sys.modules if m.startswith("detection")]:
        monkeypatch.delitem(sys.modules, name)
    importlib.import_module("detection.cli_evaluate")
    importlib.import_module("detection.baselines")
    importlib.import_module("detection.evaluation")
    from detection.cli_evaluate import hindsight_available

    assert hindsight_available() is False


def test_hindsight_is_available_with_ruptures() -> None:
    pytest.importorskip("ruptures")
    from detection.cli_evaluate import hindsight_available

    assert hindsight_available() is True
